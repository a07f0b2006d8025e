"""A hardening recipe, tried on a finished vlc-harden run's mined set without searching again.

`vlc-harden --retrain-steps`'s retraining (the starting checkpoint trained once on every episode
OUT/mined holds, with `--round.*`'s recipe), except that the weights are saved to `--save`
whatever the gates say: their figures (`val_r1`, `gate_selection`) are what a recipe study
compares. Minutes where a rerun of the rounds takes hours; but the mined set was found against
the run's own critics, not against the retrained one.

    .venv/bin/python scripts/harden_replay.py --checkpoint models/vlc-mw50 --data data/mw50-loop \\
        --out runs/harden-mw50 --retrain-steps 300 --round.anchor 1 \\
        --round.gate-data data/mw50-gate2 --save runs/replay/anchor-1
"""

from __future__ import annotations

import dataclasses
import pathlib

import tyro

from vlc_trainer.harden import retrain
from vlc_trainer.harden_cli import Args


@dataclasses.dataclass(frozen=True)
class Replay(Args):
    save: pathlib.Path = pathlib.Path("runs/replay/retrained")
    """Save the retrained weights here (a checkpoint directory) and its entry as SAVE.entry.json."""


def main(replay: Replay) -> dict:
    if not replay.retrain_steps:  # the first studies gave the steps as a round's
        replay = dataclasses.replace(replay, retrain_steps=replay.round.steps_per_round)
    # the weights are kept whatever the gates say: their figures are what the study compares
    loose = dataclasses.replace(replay.round, gate_margin=1.0, gate_selection_margin=1.0)
    return retrain(
        dataclasses.replace(replay, round=loose),
        out=replay.save,
        record=replay.save.with_name(f"{replay.save.name}.entry.json"),
    )


if __name__ == "__main__":
    main(tyro.cli(Replay))
