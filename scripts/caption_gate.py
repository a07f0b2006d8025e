"""The per-caption gate (`--round.caption-gate-margin`) applied to a caption-tuned checkpoint afterwards.

For each tuned caption, its own figures on the gate data (success VOC, its scenes' selection)
under the checkpoint and under the starting one; every caption whose figures fell by more than
the margin gets its offsets (all of them, with the deep adapter) set back to the starting
checkpoint's (zero where it has none), and the result is saved:

    python scripts/caption_gate.py runs/harden-eval6/published/round-0002 --start models/vlc-mw50 \\
        --gate-data data/mw50-gate2 --margin 0.1 --save runs/caption-gate/eval6
"""

from __future__ import annotations

import argparse
import json
import pathlib

from vlc_service import checkpoint
from vlc_trainer.loop.caption_tuning import caption_state, gate_record, set_caption_rows, with_tuned_captions
from vlc_trainer.loop.gate import SelectionGate, captions_that_fell


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("tuned", type=pathlib.Path)
    parser.add_argument("--start", type=pathlib.Path, required=True, help="the checkpoint the tuning started from")
    parser.add_argument("--gate-data", type=pathlib.Path, nargs="+", required=True)
    parser.add_argument("--margin", type=float, default=0.1)
    parser.add_argument("--save", type=pathlib.Path, required=True)
    args = parser.parse_args()
    try:
        tuned, config = checkpoint.load(args.tuned)
        start, _ = checkpoint.load(args.start)
    except checkpoint.CheckpointError as err:
        parser.error(str(err))
    own = tuned.caption_parameters()
    if not own:
        parser.error(f"{args.tuned} tunes no caption (no caption_offsets): nothing to gate")
    if args.save.resolve() in (args.tuned.resolve(), args.start.resolve()):
        parser.error("--save must be a new directory, not one of the checkpoints read")
    moved = {c for c, row in tuned.caption_rows.items() if any(p[row].abs().sum() > 0 for p in own.values())}
    gate = SelectionGate(tuned, tuple(args.gate_data), list(config.captions))
    before, after = gate.per_caption(start, moved), gate.per_caption(tuned, moved)
    reverted = captions_that_fell(before, after, args.margin)
    # the start in the tuned critic's layout (its own rows where it has them, zero elsewhere)
    laid_out = with_tuned_captions(start, config.model.tuned_captions, config.model.caption_adapter)
    set_caption_rows(tuned, reverted, caption_state(laid_out))
    start_config = checkpoint.read_config(args.start)
    loop = {**(config.loop or {}), **gate_record(args.margin, reverted)}
    # The weights other than the offsets are the start's, so its selected step still describes them.
    extra = {"render": config.render, "tasks": list(config.tasks), "captions": list(config.captions),
             "selected": config.selected or start_config.selected, "loop": loop}  # fmt: skip
    version = checkpoint.save(args.save, tuned, extra=extra)
    report = {"tuned": str(args.tuned), "version": version, "margin": args.margin, "reverted": reverted,
              "figures": {c: {"start": before.get(c), "tuned": after[c]} for c in sorted(after)}}  # fmt: skip
    (args.save / "caption-gate.json").write_text(json.dumps(report, indent=1) + "\n")
    print(json.dumps({k: report[k] for k in ("version", "reverted")}))


if __name__ == "__main__":
    main()
