"""The torch-free part of checkpoints: file names, the shipped default, and config.json (`CheckpointConfig`).

Commands import this before parsing their arguments, so `--help` and a bad argument answer
without loading torch (checkpoint.py, which re-exports all of it, holds the weights' side).
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
from typing import Any

from vlc_client.atomic_files import write_text
from vlc_client.render_spec import RenderSpec
from vlc_service.model.config import ModelConfig

CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"
CAPTIONS_FILE = "captions.safetensors"


def default_checkpoint() -> pathlib.Path:
    """The shipped models/vlc-mw50 of this repository (the packages install editable from it)."""
    return pathlib.Path(__file__).resolve().parents[3] / "models" / "vlc-mw50"


class CheckpointError(ValueError):
    """A checkpoint is missing, malformed, or does not fit its config."""


@dataclasses.dataclass(frozen=True)
class CheckpointConfig:
    """A checkpoint's config.json, typed. This class is its one reader and writer: everything
    else takes these fields, never the file's keys, and older files' differences are met here
    (and in `ModelConfig.from_dict` for the model's own fields).

    A file records: the critic's architecture (`model`), how its frames were rendered
    (`render`: the one owner of the frame size, which the model itself does not fix), the version derived from its weights,
    the tasks and captions it was trained on, the pretrained tower its head was trained on
    (`tower`: name and sha256), and what made it: vlc-train's validation entry that selected
    it (`selected`) or its latest (`last`, in OUT/last), or vlc-loop's round (`loop`).
    """

    model: ModelConfig
    render: RenderSpec
    version: str | None = None
    tasks: tuple[str, ...] = ()
    captions: tuple[str, ...] = ()
    tower: dict[str, str] | None = None
    selected: dict[str, Any] | None = None
    last: dict[str, Any] | None = None
    loop: dict[str, Any] | None = None

    @classmethod
    def from_dict(cls, data: Any, where: str = CONFIG_FILE) -> CheckpointConfig:
        """The parsed JSON of a config.json; CheckpointError naming `where` and what is wrong."""
        if not isinstance(data, dict) or not isinstance(data.get("model"), dict):
            raise CheckpointError(f"{where} has no 'model' section")
        unknown = sorted(set(data) - {f.name for f in dataclasses.fields(cls)})
        if unknown:
            raise CheckpointError(f"{where}: unknown field(s) {unknown}")
        if not isinstance(data.get("render"), dict):
            raise CheckpointError(f"{where} has no 'render' section: how its frames are rendered, and their size")
        try:
            render = RenderSpec.from_dict(data["render"])
        except (TypeError, ValueError) as err:
            raise CheckpointError(f"{where}: bad render spec: {err}") from err
        if render.width != render.height:
            raise CheckpointError(f"{where}: the critic takes square frames; its render spec makes "
                                  f"{render.width}x{render.height}")  # fmt: skip
        model_fields = dict(data["model"])
        legacy_size = model_fields.pop("image_size", None)  # files before the render spec owned the size
        if legacy_size is not None and (render.width, render.height) != (legacy_size, legacy_size):
            raise CheckpointError(f"{where}: the model was trained on {legacy_size}x{legacy_size} frames, "
                                  f"its render spec makes {render.width}x{render.height}")  # fmt: skip
        try:
            model = ModelConfig.from_dict(model_fields)
        except (TypeError, ValueError) as err:
            raise CheckpointError(f"{where}: bad model config: {err}") from err
        return cls(model=model, render=render, version=data.get("version"), tasks=tuple(data.get("tasks") or ()),
                   captions=tuple(data.get("captions") or ()), tower=data.get("tower"), selected=data.get("selected"),
                   last=data.get("last"), loop=data.get("loop"))  # fmt: skip

    @classmethod
    def from_json(cls, text: str, where: str = CONFIG_FILE) -> CheckpointConfig:
        try:
            data = json.loads(text)
        except ValueError as err:
            raise CheckpointError(f"{where} is not JSON: {err}") from None
        return cls.from_dict(data, where)

    def to_dict(self) -> dict[str, Any]:
        """The file's JSON object (fields that are not set are left out)."""
        data = {"model": self.model.to_dict(), "render": self.render.to_dict(),
                "version": self.version, "tasks": list(self.tasks), "captions": list(self.captions),
                "tower": self.tower, "selected": self.selected, "last": self.last, "loop": self.loop}  # fmt: skip
        return {k: v for k, v in data.items() if v not in (None, [])}

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True) + "\n"

    def write(self, directory: str | os.PathLike[str]) -> None:
        """DIR/config.json, atomically."""
        write_text(pathlib.Path(directory) / CONFIG_FILE, self.to_json())

    def replace(self, **changes: Any) -> CheckpointConfig:
        return dataclasses.replace(self, **changes)


def read_config(directory: str | os.PathLike[str]) -> CheckpointConfig:
    """DIR/config.json, checked (a bad render spec is refused here, not when an actor renders it)."""
    path = pathlib.Path(directory) / CONFIG_FILE
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise CheckpointError(f"{directory} is not a checkpoint: it has no {CONFIG_FILE}") from None
    except OSError as err:
        raise CheckpointError(f"unreadable {path}: {err}") from err
    return CheckpointConfig.from_json(text, where=str(path))
