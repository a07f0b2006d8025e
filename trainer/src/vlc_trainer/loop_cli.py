"""vlc-loop: the closed loop. The critic keeps learning from the actors' own episodes.

Runs beside `vlc-server --publish-episodes` and the actors. Every finished episode the server
scored arrives as its frames' frozen tower features with its caption and outcome (success at
any step); the last --ring of each caption are kept. Every --episodes-per-round new episodes
(or --round-minutes, with at least --min-episodes), a round fine-tunes the temporal model
(the tower stays frozen) for --steps-per-round steps, each on one batch of the offline
training data (so it does not forget) and one on-policy batch, where the policy's failures
are negatives for their own caption and its successes are positives. The new weights are
published to the servers (hot-swapped for new episodes) only if offline validation R@1 stays
within --gate-margin of the starting checkpoint's; otherwise the round says so and is dropped.
With each published checkpoint every actor is sent the new critic's scores of its episodes
still in the ring (--relabel), and rewrites the rewards its replay buffer holds for them.
Every round is a line of OUT/rounds.jsonl. If vlc-loop dies, the servers keep serving the last
model it published.

    vlc-server --checkpoint models/vlc-mw50 --publish-episodes &
    vlc-loop --checkpoint models/vlc-mw50 --data data/mw50-paper --out runs/loop &
    vlc-actor --task door-close-v3 --reward vlc --out runs/door-close   # vlc: the critic's reward + sparse success
"""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Annotated, Literal

import tyro

from vlc_client.bus import BusConfig
from vlc_client.entrypoint import deferred
from vlc_client.keys import DEFAULT_NAMESPACE
from vlc_client.tasks import resolve_tasks
from vlc_trainer import entrypoint
from vlc_trainer.rerun_scalars import check_target
from vlc_trainer.train_cli import BatchRecipe


@dataclasses.dataclass(frozen=True, kw_only=True)
class RoundSettings(BatchRecipe):
    """How one round of the closed loop trains and gates: vlc-loop's and vlc-harden's (`--round.*`); its offline
    batch is vlc-train's (the BatchRecipe: negatives, batch sizes, weight decay, alpha, validation split)."""

    steps_per_round: int = 100
    """Optimizer steps of a round (each: one offline batch and one on-policy batch)."""
    lr: float = 1e-4
    """AdamW learning rate, constant (the weights start trained)."""
    on_policy_failures: int = 16
    """On-policy failures per on-policy batch (vlc-harden: mined non-solutions)."""
    p_on_policy: float = 0.5
    """For a caption with on-policy successes and offline ones: how often its positive is on-policy."""
    on_policy_weight: float = 1.0
    """Weight of the on-policy batch's loss beside the offline batch's."""
    failure_rise: float = 1.0
    """Weight of the on-policy failures' rise under their own caption (their scores held flat)."""
    gate_margin: float = 0.05
    """Publish only if offline validation R@1 falls by at most this much from the starting checkpoint's."""
    gate_data: tuple[pathlib.Path, ...] = ()
    """Shared-scene datasets (vlc-datagen --scenes, never trained on, never the set results are reported on) for a second gate: publish only if selection there (vlc-eval's: the success above every failure of its scene) falls by at most --gate-selection-margin from the starting checkpoint's."""
    gate_selection_margin: float = 0.02
    """How far selection on --gate-data may fall from the starting checkpoint's."""
    anchor: float = 0.0
    """Weight of holding the offline batch's scores to the starting checkpoint's (the mean squared difference of their logits, caption x clip x step): what it already ranks well is kept while the mined batch moves the rest. 0: off."""
    anchor_on_policy_captions: bool = True
    """The anchor holds the rows of the captions the on-policy (mined) episodes are of too; --round.no-anchor-on-policy-captions leaves those free and holds only the others'."""
    tune: Literal["all", "captions", "captions-deep"] = "all"
    """What a round trains: "all" (every weight vlc-train trains), "captions" (only a learned offset on the caption token of each caption the round has an on-policy or mined failure of, every other weight frozen: the other captions score exactly as the starting checkpoint does, so no anchor is needed; on a checkpoint with the deep adapter, its token offsets alone, the deep rows kept as they are) or "captions-deep" (the same captions, each with an offset on its token's input to every transformer layer and on the score head's weights: more room per caption, still nothing shared)."""
    caption_lr: float = 1e-2
    """--tune captions / captions-deep: the offsets' AdamW learning rate (they start at zero, and one vector per caption moves far less per step than the weights do)."""
    caption_gate_margin: float | None = None
    """--tune captions with --gate-data: after each round, put back the offset of every caption whose own figures on the gate data (success VOC: does its score rise over a success; selection on its scenes) fell by more than this from the starting checkpoint's, so one caption's bad offset cannot ship with the good ones. None: off."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.steps_per_round < 1:
            raise ValueError(f"--steps-per-round must be >= 1, got {self.steps_per_round}")
        if self.lr <= 0:
            raise ValueError(f"--lr must be > 0, got {self.lr}")
        for name in ("on_policy_failures", "on_policy_weight", "failure_rise", "gate_margin", "gate_selection_margin",
                     "anchor"):  # fmt: skip
            if getattr(self, name) < 0:
                raise ValueError(f"--{name.replace('_', '-')} must be >= 0, got {getattr(self, name)}")
        if not 0 <= self.p_on_policy <= 1:
            raise ValueError("--p-on-policy must be in [0, 1]")
        if self.caption_lr <= 0:
            raise ValueError(f"--caption-lr must be > 0, got {self.caption_lr}")
        if self.caption_gate_margin is not None and (self.caption_gate_margin < 0 or self.tune == "all"
                                                     or not self.gate_data):  # fmt: skip
            raise ValueError(
                "--caption-gate-margin needs --tune captions or captions-deep, --gate-data and a margin >= 0"
            )
        for path in self.gate_data:
            if not path.exists():
                raise ValueError(f"--gate-data {path} does not exist")


@dataclasses.dataclass(frozen=True, kw_only=True)
class Args(RoundSettings):
    checkpoint: pathlib.Path
    """The checkpoint the servers start with (the loop fine-tunes from it)."""
    data: tuple[pathlib.Path, ...]
    """Offline datasets rendered as the checkpoint's frames (its training data): mixed into every step, and their validation split gates each round."""
    out: pathlib.Path = pathlib.Path("runs/loop")
    """Run directory: OUT/rounds.jsonl (one line a round), OUT/published/<round> (the last few published checkpoints), OUT/episodes (the ring as a dataset)."""
    tasks: str = "mw50"
    """Offline tasks to mix in: mw50, mw40, mw10 or a comma list."""
    ring: int = 64
    """On-policy episodes kept per caption (the oldest go first)."""
    episodes_per_round: int = 10
    """A round starts once this many new episodes arrived ..."""
    round_minutes: float = 10.0
    """... or this long after the last round, if at least --min-episodes arrived."""
    min_episodes: int = 2
    max_rounds: int = 0
    """Stop after this many rounds (0: until Ctrl-C or --max-minutes)."""
    max_minutes: float = 0.0
    """Stop after this long (0: no limit)."""
    keep_published: int = 3
    """Published checkpoints kept on disk in OUT/published."""
    publish: bool = True
    """Hand the gated checkpoints to the servers over the bus."""
    save_episodes: bool = True
    """Keep the ring on disk too, as a dataset vlc-train reads (OUT/episodes: records, scores and the frozen features, no frames; bounded as the ring)."""
    relabel: bool = True
    """With each published checkpoint, send every actor the new critic's scores of its episodes in the ring, so it rewrites the rewards its replay buffer holds for them (vlc-actor --relabel)."""
    publish_hold_s: float = 30.0
    """When the loop stops (--max-rounds, --max-minutes, Ctrl-C), keep serving the last published model's bytes this long, for servers still fetching it."""
    namespace: str = DEFAULT_NAMESPACE
    bus: Annotated[BusConfig, tyro.conf.OmitArgPrefixes] = BusConfig()
    """Where to join the bus (no --listen/--connect: connect to tcp/127.0.0.1:7447, where vlc-server listens)."""
    rerun: str | None = None
    """Each round's figures to Rerun too: save:PATH.rrd or connect:URL."""
    seed: int = 0
    threads: int = 1
    """Torch threads (leave the other cores to the server and the actors)."""
    progress: bool = True

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("ring", "episodes_per_round", "min_episodes", "keep_published", "threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(self, name)}")
        if self.round_minutes <= 0:
            raise ValueError(f"--round-minutes must be > 0, got {self.round_minutes}")
        for name in ("max_rounds", "max_minutes", "publish_hold_s"):
            if getattr(self, name) < 0:
                raise ValueError(f"--{name.replace('_', '-')} must be >= 0, got {getattr(self, name)}")
        check_target(self.rerun)
        resolve_tasks(self.tasks)


def cli() -> None:
    entrypoint.run("vlc-loop", Args, deferred("vlc_trainer.loop.main:main"), __doc__)


if __name__ == "__main__":  # python -m vlc_trainer.loop_cli (vlc-bench rl runs it so)
    cli()
