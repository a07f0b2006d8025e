"""Caption paraphrases for training: a cheap lever for captions the critic never saw.

With 40 training tasks and one caption each, the temporal model can memorise 40 caption
embeddings instead of reading MiniLM's semantics. `paraphrases.tsv` holds three hand-written
paraphrases per task (written once for this project); with `vlc-train --paraphrases` each
batch uses the task's canonical caption or one of them at random. Serving and evaluation keep
the canonical captions of `vlc_client.sim` (the contract with actors).
"""

from __future__ import annotations

import functools
from importlib import resources

from vlc_client.tasks import caption_of


@functools.cache
def _table() -> dict[str, tuple[str, ...]]:
    text = resources.files("vlc_trainer.text").joinpath("paraphrases.tsv").read_text("utf-8")
    lines = [line.split("\t") for line in text.strip().splitlines()]
    if lines[0] != ["task", "paraphrase"]:
        raise ValueError(f"paraphrases.tsv: unexpected header {lines[0]}")
    table: dict[str, list[str]] = {}
    for task, paraphrase in lines[1:]:
        table.setdefault(task, []).append(paraphrase)
    return {task: tuple(v) for task, v in table.items()}


def paraphrases_of(task: str) -> tuple[str, ...]:
    """The task's hand-written paraphrases (none for a task the file does not list)."""
    caption_of(task)  # a clear error for an unknown task name
    return _table().get(task, ())
