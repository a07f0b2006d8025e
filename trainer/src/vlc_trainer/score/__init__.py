"""`vlc-score`: a video from disk scored by the critic (in process or through a server)."""
