"""The torch-free part of checkpoints: file names, the shipped default, config.json and its render spec.

Commands import this before parsing their arguments, so `--help` and a bad argument answer
without loading torch (checkpoint.py, which re-exports all of it, holds the weights' side).
"""

from __future__ import annotations

import json
import os
import pathlib
from typing import Any

from vlc_client.render_spec import RenderSpec

CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"
CAPTIONS_FILE = "captions.safetensors"


def default_checkpoint() -> pathlib.Path:
    """The shipped models/vlc-mw50 of this repository (the packages install editable from it)."""
    return pathlib.Path(__file__).resolve().parents[3] / "models" / "vlc-mw50"


class CheckpointError(Exception):
    """A checkpoint is missing, malformed, or does not fit its config."""


def read_config(directory: str | os.PathLike[str]) -> dict[str, Any]:
    path = pathlib.Path(directory) / CONFIG_FILE
    try:
        config = json.loads(path.read_text())
    except FileNotFoundError:
        raise CheckpointError(f"{directory} is not a checkpoint: it has no {CONFIG_FILE}") from None
    except (OSError, ValueError) as err:
        raise CheckpointError(f"unreadable {path}: {err}") from err
    if not isinstance(config, dict) or "model" not in config:
        raise CheckpointError(f"{path} has no 'model' section")
    render_of(config, where=str(path))  # a bad spec is refused here, not when an actor renders it
    return config


def render_of(config: dict[str, Any], where: str = CONFIG_FILE) -> RenderSpec | None:
    """The render spec a config.json records (None if it records none); CheckpointError if malformed."""
    if config.get("render") is None:
        return None
    try:
        return RenderSpec.from_dict(config["render"])
    except (TypeError, ValueError) as err:
        raise CheckpointError(f"{where}: bad render spec: {err}") from err
