"""vlc-train's run directory OUT: what each validation keeps there, and resuming from it.

- OUT/best: the checkpoint with the lowest validation video->text cross-entropy so far.
- OUT/last: the latest checkpoint with the optimizer's and the batch rng's state (resumable).
- OUT/history.jsonl: a line per validation, the step's losses and validation figures.
"""

from __future__ import annotations

import json
import math
import pathlib
from typing import Any

import numpy as np
import torch
import tqdm

from vlc_service import checkpoint
from vlc_service.model import Critic
from vlc_trainer.publishing import TrainingPublisher
from vlc_trainer.train_state import has_state, load_state, save_state


def resume(last: pathlib.Path, critic: Critic, optimizer, rng: np.random.Generator, device) -> tuple[int, float]:
    """(first step, best validation score so far): OUT/last loaded into the critic, the optimizer
    and the rng when it holds a run to resume, else a fresh start."""
    if not has_state(last):
        return 0, math.inf
    resumed, _ = checkpoint.load(last, device)
    if resumed.config != critic.config:
        raise ValueError(f"{last} was trained with another model config; use another --out or --no-resume")
    critic.load_state_dict(resumed.state_dict())
    meta = load_state(last, optimizer, rng)
    return meta["step"], meta["best"]


class Saver:
    """What each validation keeps: OUT/best (and its publication) when the score improved,
    OUT/last with the optimizer's state always, and a line of OUT/history.jsonl."""

    def __init__(self, out: pathlib.Path, critic: Critic, optimizer, rng: np.random.Generator, best: float,
                 extra: dict[str, Any], args: dict[str, Any], publisher: TrainingPublisher | None) -> None:  # fmt: skip
        self.critic, self.optimizer, self.rng, self.best = critic, optimizer, rng, best
        self.extra, self.args, self.publisher = extra, args, publisher
        self.out, self.last, self.best_dir = out, out / "last", out / "best"
        self.history: list[dict[str, Any]] = []

    def save(self, step: int, losses: dict[str, torch.Tensor], metrics: dict[str, float]) -> None:
        """After `step` optimizer steps: record `losses` and the validation `metrics`."""
        entry = {"step": step, **{k: round(v.item(), 5) for k, v in losses.items()}, **metrics}
        score = metrics["val_video_to_text"]
        if math.isnan(score) or score < self.best:  # no held-out successes: keep the latest
            self.best = score if not math.isnan(score) else self.best
            checkpoint.save(self.best_dir, self.critic, extra={**self.extra, "selected": entry})
            if self.publisher:
                tqdm.tqdm.write(f"vlc-train: step {step}: published {self.publisher.publish(self.best_dir)}")
        checkpoint.save(self.last, self.critic, extra={**self.extra, "last": entry})
        save_state(self.last, self.optimizer, self.rng, {"step": step, "best": self.best, "args": self.args})
        self.history.append(entry)
        with open(self.out / "history.jsonl", "a") as f:
            f.write(json.dumps(entry) + "\n")
