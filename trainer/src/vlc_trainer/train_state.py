"""Resumable training state without pickle: tensors in safetensors, the rest in JSON.

DIR/trainer_state.safetensors   optimizer moments, torch RNG state
DIR/trainer_state.json          step, optimizer hyper-parameters, numpy RNG state, best score
"""

from __future__ import annotations

import json
import pathlib
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file, save_file

from vlc_client.atomic_files import replacing, write_text

TENSORS = "trainer_state.safetensors"
META = "trainer_state.json"


def save_state(
    directory: pathlib.Path, optimizer: torch.optim.Optimizer, rng: np.random.Generator, meta: dict[str, Any]
) -> None:
    state = optimizer.state_dict()
    tensors = {
        f"opt.{index}.{name}": value.detach().cpu().contiguous()
        for index, entries in state["state"].items()
        for name, value in entries.items()
    }
    tensors["torch_rng"] = torch.get_rng_state()
    with replacing(directory / TENSORS) as tmp:
        save_file(tensors, str(tmp))
    doc = {**meta, "param_groups": state["param_groups"], "numpy_rng": rng.bit_generator.state}
    write_text(directory / META, json.dumps(doc, indent=2, sort_keys=True) + "\n")


def load_state(directory: pathlib.Path, optimizer: torch.optim.Optimizer, rng: np.random.Generator) -> dict[str, Any]:
    """Restore optimizer and RNGs in place; returns the JSON metadata (step, best, ...)."""
    tensors = load_file(str(directory / TENSORS))
    doc = json.loads((directory / META).read_text())
    state: dict[int, dict[str, torch.Tensor]] = {}
    for key, value in tensors.items():
        if key.startswith("opt."):
            _, index, name = key.split(".", 2)
            state.setdefault(int(index), {})[name] = value
    optimizer.load_state_dict({"state": state, "param_groups": doc.pop("param_groups")})
    torch.set_rng_state(tensors["torch_rng"])
    rng.bit_generator.state = doc.pop("numpy_rng")
    return doc


def has_state(directory: pathlib.Path) -> bool:
    return (directory / TENSORS).is_file() and (directory / META).is_file()
