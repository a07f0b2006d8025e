"""VLC Critic trainer: data generation (`vlc-datagen`), and later training and evaluation."""

__version__ = "0.1.0"
