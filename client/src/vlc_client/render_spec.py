"""How frames are rendered, as one typed value with no simulator behind it.

A `RenderSpec` is recorded in every dataset (dataset.json) and checkpoint (config.json) as
JSON, and served in `Status.render` as the `vlc.v1.RenderSpec` message, so the critic sees
at RL time what it saw in training. This module imports neither mujoco nor torch: the server
and any client compare specs with it; `vlc_client.sim.render` renders them. Shadows and
reflections are off by default: on this project's CPU machines they cost about 5x per frame
(BENCHMARKS.md) and carry nothing a reward needs. Multisampling (MSAA) stays at MuJoCo's 4
samples, what every shipped dataset and checkpoint was rendered with: 0 makes a frame about
2x cheaper on llvmpipe, but a critic trained at 4 scores such frames differently, so it
is part of the spec like the rest.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from vlc_client import proto

# Meta-World's corner cameras look at the table upside down in MuJoCo's image convention
# (table on top; checked by eye for each camera at 96 px, see BENCHMARKS.md); a 180° turn
# gives the upright view, as the official VLC code does. The others render upright.
CAMERA_ROTATE_180: dict[str, bool] = {
    "corner": True,
    "corner2": True,
    "corner3": True,
    "corner4": True,
    "topview": False,
    "behindGripper": False,
    "gripperPOV": False,
}
CAMERAS: tuple[str, ...] = tuple(CAMERA_ROTATE_180)
# Frames that were never rendered here (a LeRobot dataset's camera, a real robot's): a spec
# with this camera says their size only; nothing can render it.
RECORDED = "recorded"
MIN_SIZE, MAX_SIZE = 16, 1024
MULTISAMPLE = (0, 2, 4, 8, 16)
# What a spec that names no multisampling means: MuJoCo's default, in every file written before the field.
DEFAULT_MULTISAMPLE = 4
DEFAULT_SIZE = 96  # pixels a side: the shipped critics' frames


@dataclasses.dataclass(frozen=True)
class RenderSpec:
    """How frames are rendered; recorded with every dataset and checkpoint."""

    camera: str = "corner"
    """Meta-World camera: corner, corner2, corner3, corner4, topview, behindGripper, gripperPOV (or "recorded": frames from outside Meta-World, which no actor can render)."""
    width: int = DEFAULT_SIZE
    """Frame width in pixels (16-1024)."""
    height: int = DEFAULT_SIZE
    """Frame height in pixels (16-1024)."""
    shadows: bool = False
    """MuJoCo shadows (about 5x slower on the CPU)."""
    reflections: bool = False
    """MuJoCo reflections."""
    multisample: int = DEFAULT_MULTISAMPLE
    """MSAA samples per pixel (0, 2, 4, 8, 16): 0 is about 2x cheaper on the CPU, but the critic must be trained on the same."""

    def __post_init__(self) -> None:
        if self.camera not in CAMERA_ROTATE_180 and self.camera != RECORDED:
            raise ValueError(f"unknown camera {self.camera!r}; choose one of {', '.join(CAMERAS)}")
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not MIN_SIZE <= value <= MAX_SIZE:
                raise ValueError(f"bad resolution: {name}={value!r}, expected an integer in {MIN_SIZE}-{MAX_SIZE}")
        for name in ("shadows", "reflections"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be true or false, got {getattr(self, name)!r}")
        if isinstance(self.multisample, bool) or self.multisample not in MULTISAMPLE:
            raise ValueError(
                f"bad multisample={self.multisample!r}, expected one of {', '.join(map(str, MULTISAMPLE))}"
            )

    @property
    def rotate_180(self) -> bool:
        return CAMERA_ROTATE_180.get(self.camera, False)

    # -- JSON (dataset.json, config.json) ----------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """The JSON object; `multisample` only when it is not 4, so that every file written before
        the field (datasets, checkpoints, feature-cache keys) still equals what is written now."""
        fields = dataclasses.asdict(self)
        if self.multisample == DEFAULT_MULTISAMPLE:
            del fields["multisample"]
        return {**fields, "rotate_180": self.rotate_180}

    @classmethod
    def from_dict(cls, data: Any) -> RenderSpec:
        """The spec of a JSON object; missing fields take their defaults, unknown ones are an error."""
        if not isinstance(data, dict):
            raise ValueError(f"a render spec is a JSON object, got {data!r}")
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - fields - {"rotate_180"}
        if unknown:
            raise ValueError(f"unknown render spec field(s) {', '.join(sorted(unknown))} in {data!r}")
        spec = cls(**{k: v for k, v in data.items() if k in fields})
        spec._check_rotation(data.get("rotate_180", spec.rotate_180))
        return spec

    # -- the wire (Status.render) ------------------------------------------------------------

    def to_proto(self) -> proto.RenderSpec:
        return proto.RenderSpec(**dataclasses.asdict(self), rotate_180=self.rotate_180)  # multisample always

    @classmethod
    def from_proto(cls, message: proto.RenderSpec) -> RenderSpec:
        multisample = message.multisample if message.HasField("multisample") else DEFAULT_MULTISAMPLE  # an older server
        spec = cls(message.camera, message.width, message.height, message.shadows, message.reflections, multisample)
        spec._check_rotation(message.rotate_180)
        return spec

    @classmethod
    def served_in(cls, status: proto.Status) -> RenderSpec | None:
        """The spec a server's Status carries (None from an older server that sends none)."""
        return cls.from_proto(status.render) if status.HasField("render") else None

    def _check_rotation(self, rotate_180: Any) -> None:
        if rotate_180 != self.rotate_180:  # written by another rule than ours: frames would be turned wrongly
            raise ValueError(f"rotate_180={rotate_180!r} contradicts camera {self.camera!r} ({self.rotate_180})")
