"""VLC Critic client: wire schema, bus keys, and the shared Meta-World env + renderer.

The core (`vlc_client.proto`, `vlc_client.keys`) needs only protobuf and numpy; the
simulator (`vlc_client.sim`) sits behind the `sim` extra.
"""

__version__ = "0.1.0"
