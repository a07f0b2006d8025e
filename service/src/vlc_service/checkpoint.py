"""Checkpoints: a directory with `config.json` + `model.safetensors`, never pickle.

    DIR/config.json          {"model": ModelConfig, "render": RenderSpec, "version": ..., ...}
    DIR/model.safetensors    the trained weights (the frozen MiniLM and frozen tower are not among them)

A pretrained image tower's weights come from its wheel; `config.json` records its name and
sha256 ("tower"), and loading refuses a checkpoint whose head was trained on another tower's
features than the one installed here.

The version is derived from the weights: "vlc-" + the first 12 hex digits of the sha256 of
`model.safetensors`, so two checkpoints with the same version hold the same numbers.
"""

from __future__ import annotations

import hashlib
import json
import os
import pathlib
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from vlc_service.model import Critic, ModelConfig

CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"


def default_checkpoint() -> pathlib.Path:
    """The shipped models/vlc-mw50 of this repository (the packages install editable from it)."""
    return pathlib.Path(__file__).resolve().parents[3] / "models" / "vlc-mw50"


class CheckpointError(Exception):
    """A checkpoint is missing, malformed, or does not fit its config."""


def version_of(weights: bytes | pathlib.Path) -> str:
    data = weights.read_bytes() if isinstance(weights, pathlib.Path) else weights
    return "vlc-" + hashlib.sha256(data).hexdigest()[:12]


def save(directory: str | os.PathLike[str], model: Critic, extra: dict[str, Any] | None = None) -> str:
    """Write the checkpoint (atomically per file); returns its version."""
    directory = pathlib.Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    tensors = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    tmp = directory / f".{WEIGHTS_FILE}.tmp"
    save_file(tensors, str(tmp))
    version = version_of(tmp)
    os.replace(tmp, directory / WEIGHTS_FILE)
    config = {**(extra or {}), "model": model.config.to_dict(), "version": version}
    if model.tower is not None:
        config["tower"] = model.tower.identity()
    tmp = directory / f".{CONFIG_FILE}.tmp"
    tmp.write_text(json.dumps(config, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, directory / CONFIG_FILE)
    return version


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
    return config


def load(directory: str | os.PathLike[str], device: str | torch.device = "cpu") -> tuple[Critic, dict[str, Any]]:
    """The model (in eval mode) and its config.json; CheckpointError naming what is wrong."""
    directory = pathlib.Path(directory)
    config = read_config(directory)
    try:
        model_config = ModelConfig.from_dict(config["model"])
    except (TypeError, ValueError) as err:
        raise CheckpointError(f"{directory / CONFIG_FILE}: bad model config: {err}") from err
    weights = directory / WEIGHTS_FILE
    if not weights.is_file():
        raise CheckpointError(f"{directory} has no {WEIGHTS_FILE}")
    version = version_of(weights)
    if config.get("version") not in (None, version):
        raise CheckpointError(
            f"{weights} does not match its config: version {config['version']} recorded, weights give {version}"
        )
    try:
        tensors = load_file(str(weights))
    except (SafetensorError, OSError, ValueError) as err:
        raise CheckpointError(f"{weights} is not a valid safetensors file: {err}") from err
    try:
        model = Critic(model_config)
    except FileNotFoundError as err:  # a pretrained tower's wheel is not installed
        raise CheckpointError(f"{directory}: {err}") from err
    if model.tower is not None:
        check_tower(directory, config.get("tower"), model.tower.identity())
    expected = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    found = {k: tuple(v.shape) for k, v in tensors.items()}
    if expected != found:
        missing = sorted(set(expected) - set(found))
        unexpected = sorted(set(found) - set(expected))
        reshaped = sorted(k for k in set(expected) & set(found) if expected[k] != found[k])
        raise CheckpointError(
            f"{weights} does not fit its config: missing {missing[:3]}, unexpected {unexpected[:3]}, "
            f"other shapes {[(k, found[k], expected[k]) for k in reshaped[:3]]}"
        )
    model.load_state_dict(tensors, strict=True)
    config["version"] = version
    return model.to(device).eval(), config


def check_tower(directory: pathlib.Path, recorded: Any, installed: dict[str, str]) -> None:
    """A head trained on one tower's features is meaningless on another's: refuse the pair."""
    if not isinstance(recorded, dict) or "sha256" not in recorded:
        raise CheckpointError(f"{directory / CONFIG_FILE} does not record the tower its head was trained on")
    if recorded != installed:
        raise CheckpointError(
            f"{directory} was trained on the tower {recorded.get('name')} sha256 {str(recorded.get('sha256'))[:12]}, "
            f"but this machine has {installed['name']} sha256 {installed['sha256'][:12]}"
        )
