"""The per-caption gate (`--round.caption-gate-margin`) applied to a caption-tuned checkpoint afterwards.

For each tuned caption, its own figures on the gate data (success VOC, its scenes' selection)
under the checkpoint and under the starting one; every caption whose figures fell by more than
the margin gets its offsets (all of them, with the deep adapter) set back to the starting
checkpoint's (zero where it has none), or, with --fallback, to the rows of the first other tuning of
the same start whose own figures for that caption hold (e.g. the token offsets where a deep
adapter fell), and the result is saved:

    python scripts/caption_gate.py runs/harden-eval6/published/round-0002 --start models/vlc-mw50 \\
        --gate-data data/mw50-gate2 --margin 0.1 --save runs/caption-gate/eval6
"""

from __future__ import annotations

import argparse
import json
import pathlib

import torch

from vlc_service import checkpoint
from vlc_trainer.loop.caption_tuning import gate_record, with_tuned_captions
from vlc_trainer.loop.gate import SelectionGate, gate_captions


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("tuned", type=pathlib.Path)
    parser.add_argument("--start", type=pathlib.Path, required=True, help="the checkpoint the tuning started from")
    parser.add_argument("--gate-data", type=pathlib.Path, nargs="+", required=True)
    parser.add_argument("--margin", type=float, default=0.1)
    parser.add_argument("--save", type=pathlib.Path, required=True)
    parser.add_argument("--fallback", type=pathlib.Path, nargs="*", default=[],
                        help="caption-tuned checkpoints of the same start, tried in order for each caption put back: "
                             "the first whose own rows for it pass the gate gives them")  # fmt: skip
    args = parser.parse_args()
    try:
        tuned, config = checkpoint.load(args.tuned)
        start, _ = checkpoint.load(args.start)
        fallbacks = [checkpoint.load(path)[0] for path in args.fallback]
    except checkpoint.CheckpointError as err:
        parser.error(str(err))
    if not tuned.caption_parameters():
        parser.error(f"{args.tuned} tunes no caption (no caption_offsets): nothing to gate")
    if args.save.resolve() in (args.tuned.resolve(), args.start.resolve()):
        parser.error("--save must be a new directory, not one of the checkpoints read")
    layout = (config.model.tuned_captions, config.model.caption_adapter)
    # the start and each fallback in the tuned critic's layout (their own rows where they have them, zero elsewhere)
    try:
        laid_out = with_tuned_captions(start, *layout)
        fallbacks = [with_tuned_captions(f, *layout) for f in fallbacks]
    except ValueError as err:  # a deep --start or --fallback for a token-tuned checkpoint
        parser.error(f"{args.tuned} tunes caption tokens only: {err}")
    for path, fallback in zip(args.fallback, fallbacks, strict=True):
        if not same_shared_weights(fallback, laid_out):
            parser.error(f"--fallback {path} has other weights than --start's: only its captions' rows may differ")
    gate = SelectionGate(tuned, tuple(args.gate_data), list(config.captions))
    put_back, from_fallback, figures = gate_captions(gate, tuned, laid_out, fallbacks, args.margin)
    taken = {c: str(args.fallback[k]) for c, k in from_fallback.items()}
    start_config = checkpoint.read_config(args.start)
    loop = {**(config.loop or {}), **gate_record(args.margin, put_back)}
    if taken:
        loop["caption_gate"]["from_fallback"] = taken
    # The weights other than the offsets are the start's, so its selected step still describes them.
    extra = {"render": config.render, "tasks": list(config.tasks), "captions": list(config.captions),
             "selected": config.selected or start_config.selected, "loop": loop}  # fmt: skip
    version = checkpoint.save(args.save, tuned, extra=extra)
    report = {"tuned": str(args.tuned), "version": version, "margin": args.margin, "reverted": put_back,
              "from_fallback": taken, "figures": figures}  # fmt: skip
    (args.save / "caption-gate.json").write_text(json.dumps(report, indent=1) + "\n")
    print(json.dumps({k: report[k] for k in ("version", "reverted", "from_fallback")}))


def same_shared_weights(a, b) -> bool:
    """Every tensor but the per-caption ones equal: the two critics differ only in captions' rows."""
    own = set(a.caption_parameters())
    theirs = b.state_dict()
    return all(torch.equal(v, theirs[k]) for k, v in a.state_dict().items() if k not in own)


if __name__ == "__main__":
    main()
