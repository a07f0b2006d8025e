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


def flags_of(config: Any, prefix: str = "", changed_only: bool = True) -> list[str]:
    """The command-line flags that give a command's config dataclass `config`, as tyro parses
    them: `--name value`, `--flag` / `--no-flag` for booleans, a tuple's items after its flag,
    nested dataclasses as `--field.name` (or `--name` where the field is annotated with tyro's
    OmitArgPrefixes). With `changed_only`, only the fields whose value is not their default: what
    a parent process passes to a child so the child's defaults stay its own."""
    import dataclasses
    import typing

    flags: list[str] = []
    dotted = f"{prefix}." if prefix else ""
    hints = typing.get_type_hints(type(config), include_extras=True)
    for field in dataclasses.fields(config):
        value = getattr(config, field.name)
        default = field.default if field.default is not dataclasses.MISSING else (
            field.default_factory() if field.default_factory is not dataclasses.MISSING else dataclasses.MISSING)  # fmt: skip
        name = dotted + field.name.replace("_", "-")
        if dataclasses.is_dataclass(value):
            flat = any(_is_omit_prefixes(m) for m in getattr(hints[field.name], "__metadata__", ()))
            flags += flags_of(value, prefix if flat else name, changed_only)
            continue
        if changed_only and value == default:
            continue
        if isinstance(value, bool):
            flags.append(f"--{name}" if value else f"--{dotted}no-{field.name.replace('_', '-')}")
        elif isinstance(value, tuple | list):
            flags += [f"--{name}", *(str(v) for v in value)]
        elif value is None:
            flags += [f"--{name}", "None"]
        else:
            flags += [f"--{name}", str(value)]
    return flags


def _is_omit_prefixes(marker: Any) -> bool:
    import tyro

    return marker is tyro.conf.OmitArgPrefixes or getattr(marker, "__name__", "") == "OmitArgPrefixes"
