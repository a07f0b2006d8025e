"""VLC Critic service: the reward model, checkpoints (on disk and over the bus), the streaming
scorer and the `vlc-server` critic; docs/design.md tells how they fit."""

__version__ = "0.1.0"
