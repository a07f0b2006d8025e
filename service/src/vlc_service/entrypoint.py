"""The service's commands run through the client core's skeleton; a bad checkpoint is one more expected error."""

from __future__ import annotations

from typing import Any

from vlc_client import entrypoint
from vlc_service.checkpoint_files import CheckpointError

EXPECTED: tuple[type[BaseException], ...] = (*entrypoint.EXPECTED, CheckpointError)


def run(name: str, args_type: type | dict[str, type], main, doc: str | None, **options: Any) -> None:
    """`vlc_client.entrypoint.run` with a CheckpointError among the expected errors."""
    entrypoint.run(name, args_type, main, doc, options.pop("expected", EXPECTED), **options)
