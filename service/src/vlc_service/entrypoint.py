"""The shared skeleton of the project's commands: `main(tyro.cli(Args))`, clear errors, exit 2."""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

import tyro

from vlc_service.checkpoint import CheckpointError

EXPECTED: tuple[type[BaseException], ...] = (ValueError, CheckpointError)


def run(
    name: str,
    args_type: type,
    main: Callable[[Any], Any],
    doc: str | None,
    expected: tuple[type[BaseException], ...] = EXPECTED,
) -> None:
    """Parse the config, call `main`; a bad input prints `NAME: error: ...` and exits 2."""
    try:
        main(tyro.cli(args_type, description=doc))
    except expected as err:
        print(f"{name}: error: {err}", file=sys.stderr)
        raise SystemExit(2) from None
    except KeyboardInterrupt:
        print(f"{name}: interrupted", file=sys.stderr)
        raise SystemExit(130) from None
