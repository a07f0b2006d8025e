"""VLC Critic service: the reward model, checkpoint I/O and the `vlc-server` critic.

Empty so far: the model lands with issue 3 and the server with issue 4. The package exists
now so that the dependency direction client <- service <- trainer holds from the start.
"""

__version__ = "0.1.0"
