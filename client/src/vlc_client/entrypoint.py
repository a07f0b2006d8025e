"""The one skeleton of the project's commands: `main(tyro.cli(Args))`, clear errors, exit codes.

Every command (`vlc-server`, `vlc-actor`, `vlc-train`, `vlc-bench`, the demo, ...) runs
through `run` (its options in a torch-free module, its work behind `deferred` where heavy),
so each prints a bad input the same way (`NAME: error: ...`, exit 2, nothing
lost) and an interrupt the same way (exit 130). The service and the trainer add the errors
of their own layers (a bad checkpoint, a bad dataset) to `expected`.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

EXPECTED: tuple[type[BaseException], ...] = (ValueError,)


def deferred(target: str) -> Callable[[Any], Any]:
    """`"module:function"`, imported when first called: a command's heavy code (torch, the
    simulator) loads after its arguments are parsed, so `--help` and a bad argument are fast."""
    module, _, name = target.partition(":")

    def call(args: Any) -> Any:
        import importlib

        return getattr(importlib.import_module(module), name)(args)

    return call


def run(
    name: str,
    args_type: type | dict[str, type],
    main: Callable[[Any], Any],
    doc: str | None,
    expected: tuple[type[BaseException], ...] = EXPECTED,
    interrupted: str = "interrupted",
    stop_on_sigterm: bool = False,
) -> None:
    """Parse the config (a dict: one subcommand per entry), call `main` with it.

    An `expected` error prints `NAME: error: ...` and exits 2; Ctrl-C prints `NAME: <interrupted>`
    and exits 130. `stop_on_sigterm`: a supervisor's SIGTERM stops `main` the way Ctrl-C does
    (once; a second one kills), for commands that save their work on the way out.
    """
    import tyro

    if isinstance(args_type, dict):
        args = tyro.extras.subcommand_cli_from_dict(args_type, description=doc)
    else:
        args = tyro.cli(args_type, description=doc)
    if stop_on_sigterm:
        from vlc_client.signals import stop_once_on_sigterm_or_ctrl_c

        stop_once_on_sigterm_or_ctrl_c()
    try:
        main(args)
    except expected as err:
        print(f"{name}: error: {err}", file=sys.stderr)
        raise SystemExit(2) from None
    except KeyboardInterrupt:
        print(f"{name}: {interrupted}", file=sys.stderr)
        raise SystemExit(130) from None
