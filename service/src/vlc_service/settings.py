"""The service's torch-free settings: the streaming scorer's `Limits`, what one message may
hold (`WireLimits`), the server's `Batching` and how the critic runs (`Inference`).

They are `vlc-server`'s options, so they live apart from the code that needs torch: the
command parses its arguments (and answers `--help`) before loading any of it.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

from vlc_client.proto import MAX_EPISODE_STEPS


@dataclasses.dataclass(frozen=True)
class Limits:
    """Bounds on the scorer's state."""

    max_episodes: int = 1024
    """Live episodes at most; a new one beyond this gets TOO_MANY_EPISODES."""
    episode_ttl_s: float = 300.0
    """An episode idle this long is evicted (its state freed)."""
    max_episode_steps: int = MAX_EPISODE_STEPS
    """Steps per episode at most (bounds one episode's memory)."""
    max_caption_chars: int = 1000
    """Longest caption accepted."""

    def __post_init__(self) -> None:
        if self.max_episodes < 1 or self.max_episode_steps < 1 or self.episode_ttl_s <= 0:
            raise ValueError(f"limits must be positive, got {self}")


@dataclasses.dataclass(frozen=True)
class WireLimits:
    """What one message to the server may hold (defined once: vlc-server's options and the server's defaults)."""

    max_payload_bytes: int = 1 << 20
    """Largest Observation accepted (bytes); larger ones get PAYLOAD_TOO_LARGE."""
    max_score_frames: int = 2000
    """Most frames in one score query."""

    def __post_init__(self) -> None:
        if self.max_payload_bytes < 1024 or self.max_score_frames < 1:
            raise ValueError(f"--max-payload-bytes must be >= 1024 and --max-score-frames >= 1, got {self}")


@dataclasses.dataclass(frozen=True)
class Batching:
    """How observations of different streams are grouped into one model call."""

    max_batch: int = 64
    """Most observations per model call."""
    batch_delay_ms: float = 2.0
    """Wait up to this long for more observations while fewer are in hand than episodes are live (0: never wait)."""
    max_queue: int = 4096
    """Observations waiting at most; beyond it each gets an OVERLOADED Error."""

    def __post_init__(self) -> None:
        if self.max_batch < 1 or self.max_queue < 1 or self.batch_delay_ms < 0:
            raise ValueError(f"batching limits must be positive, got {self}")


@dataclasses.dataclass(frozen=True)
class Inference:
    """How the critic runs while serving."""

    graph: Literal["eager", "trace", "compile"] = "trace"
    """The frozen image tower as: eager (PyTorch modules); trace (a frozen TorchScript graph of the same ops, the same numbers, made in a second at start; less CPU time per frame, see BENCHMARKS.md); compile (CUDA only: torch.compile with CUDA graphs over batches padded to powers of two, compiled at start)."""
    bf16: bool = False
    """Run the tower and the temporal model under bfloat16 autocast: for a GPU (on a CPU without AMX it is many times slower). Scores change by bf16's rounding."""
