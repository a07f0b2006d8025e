"""VLC Critic trainer: data generation, the tower-feature cache, training, evaluation, recording from the bus, benchmarks."""

__version__ = "0.1.0"
