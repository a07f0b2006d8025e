"""The trainer's commands share the service's skeleton; a bad dataset is one more expected error."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from vlc_service import entrypoint
from vlc_trainer.data import DatasetError

EXPECTED = (*entrypoint.EXPECTED, DatasetError)


def run(name: str, args_type: type, main: Callable[[Any], Any], doc: str | None) -> None:
    """Parse the config, call `main`; a bad input prints `NAME: error: ...` and exits 2."""
    entrypoint.run(name, args_type, main, doc, EXPECTED)
