"""The trainer's commands run through the client core's skeleton; a bad checkpoint or dataset is an expected error."""

from __future__ import annotations

from typing import Any

from vlc_service import entrypoint
from vlc_trainer.data import DatasetError

EXPECTED: tuple[type[BaseException], ...] = (*entrypoint.EXPECTED, DatasetError)


def run(name: str, args_type: type | dict[str, type], main, doc: str | None, **options: Any) -> None:
    """`vlc_client.entrypoint.run` with CheckpointError and DatasetError among the expected errors."""
    entrypoint.run(name, args_type, main, doc, expected=options.pop("expected", EXPECTED), **options)
