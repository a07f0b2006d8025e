"""How one `vlc-bench rl` run trains and is judged, torch-free: vlc-bench rl's options and each run of vlc-bench rl-speed."""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class RLProtocol:
    """The budget and evaluation of an RL run (vlc-actor's --total-steps, --learning-starts, ...)."""

    steps: int = 20_000
    """Environment steps per run."""
    episode_steps: int = 200
    """Episode length."""
    learning_starts: int = 2000
    """Random steps before SAC's first update."""
    eval_every: int = 2000
    """Evaluate every this many steps."""
    eval_episodes: int = 10
    """Evaluation episodes (fixed scenes)."""

    def __post_init__(self) -> None:
        if (
            min(self.steps, self.episode_steps, self.eval_episodes) < 1
            or min(self.eval_every, self.learning_starts) < 0
        ):
            raise ValueError(
                "--steps, --episode-steps, --eval-episodes must be >= 1, --eval-every and --learning-starts >= 0"
            )
