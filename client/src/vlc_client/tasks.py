"""Meta-World v3 task names, their captions, and the MW50/MW40/MW10 task sets.

Captions are the first sentences of the task descriptions in the Meta-World paper (VLC
paper, App. D), with faucet open/close following what the v3 env shows. This module reads
only its own data file, so it imports without the simulator (it is part of the client core).
"""

from __future__ import annotations

import difflib
from importlib import resources


def _load_captions() -> dict[str, str]:
    text = resources.files("vlc_client").joinpath("captions.tsv").read_text("utf-8")
    lines = [line.split("\t") for line in text.strip().splitlines()]
    header, rows = lines[0], lines[1:]
    assert header == ["task", "caption"], header
    return {task: caption for task, caption in rows}


CAPTIONS: dict[str, str] = _load_captions()
MW50: tuple[str, ...] = tuple(sorted(CAPTIONS))
# Held out for generalisation: names sorted, every 5th starting at index 0 (VLC paper §4.2).
MW10: tuple[str, ...] = MW50[::5]
MW40: tuple[str, ...] = tuple(t for t in MW50 if t not in MW10)
TASK_SETS: dict[str, tuple[str, ...]] = {"mw50": MW50, "mw40": MW40, "mw10": MW10}


def caption_of(task: str) -> str:
    """The caption of a v3 task; ValueError naming close matches for an unknown one."""
    try:
        return CAPTIONS[task]
    except KeyError:
        raise ValueError(_unknown(task)) from None


def resolve_tasks(spec: str) -> tuple[str, ...]:
    """Task names from a set name (`mw50`, `mw40`, `mw10`) or a comma-separated list.

    Order is kept, duplicates dropped; an unknown name raises ValueError naming it.
    """
    spec = spec.strip()
    if spec.lower() in TASK_SETS:
        return TASK_SETS[spec.lower()]
    names = [name.strip() for name in spec.split(",") if name.strip()]
    if not names:
        raise ValueError(f"no tasks in {spec!r}: give one of {sorted(TASK_SETS)} or a list")
    for name in names:
        if name not in CAPTIONS:
            raise ValueError(_unknown(name))
    return tuple(dict.fromkeys(names))


def _unknown(task: str) -> str:
    close = difflib.get_close_matches(task, MW50, n=3)
    hint = f"; did you mean {', '.join(close)}?" if close else ""
    return f"unknown Meta-World v3 task {task!r}{hint} (task sets: {', '.join(TASK_SETS)})"
