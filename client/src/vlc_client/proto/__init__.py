"""The v1 wire messages, generated from `proto/vlc/v1/critic.proto` (`make proto`).

Import the messages from here, not from the generated module:

    from vlc_client.proto import Observation, Reward
"""

from vlc_client.proto.vlc.v1.critic_pb2 import (
    CheckpointAnnounce,
    CheckpointFile,
    Chunk,
    ChunkRequest,
    EpisodeFeatures,
    Error,
    ErrorCode,
    Image,
    Observation,
    Relabel,
    RelabelledEpisode,
    RenderSpec,
    Reward,
    ScoreReply,
    ScoreRequest,
    Status,
)

# The longest episode any message may describe (scores, features, relabelled steps): what bounds
# the arrays a decoder allocates for one episode, on every side of the bus.
MAX_EPISODE_STEPS = 100_000

__all__ = [
    "MAX_EPISODE_STEPS",
    "CheckpointAnnounce",
    "CheckpointFile",
    "Chunk",
    "ChunkRequest",
    "EpisodeFeatures",
    "Error",
    "ErrorCode",
    "Image",
    "Observation",
    "Relabel",
    "RelabelledEpisode",
    "RenderSpec",
    "Reward",
    "ScoreReply",
    "ScoreRequest",
    "Status",
]
