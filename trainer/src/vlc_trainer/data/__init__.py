"""The episode dataset: the on-disk format that datagen writes and the trainer reads."""

from vlc_trainer.data.dataset import Dataset, DatasetWriter, read_info, read_manifest
from vlc_trainer.data.episode import DatasetError, EpisodeArrays, EpisodeRecord, read_episode, write_episode

__all__ = [
    "Dataset",
    "DatasetError",
    "DatasetWriter",
    "EpisodeArrays",
    "EpisodeRecord",
    "read_episode",
    "read_info",
    "read_manifest",
    "write_episode",
]
