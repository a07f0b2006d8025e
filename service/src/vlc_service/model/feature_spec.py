"""What a frozen tower's cached features depend on, as one JSON-able dict.

The trainer's feature cache is keyed by it (`vlc_trainer.features`), and the server sends it
with every episode it hands to the closed loop (`vlc_service.episodes`), so features made by
another tower, cut, frame size or rendering are never mixed with these.
"""

from __future__ import annotations

from typing import Any

from vlc_client.render_spec import RenderSpec
from vlc_service.model.critic import Critic


def feature_spec(critic: Critic, render: RenderSpec) -> dict[str, Any]:
    """Everything the cached numbers depend on (format 1), for frames rendered as `render`.
    `image_size` is the spec's width (it names the cache directory); `views` stays at 1, the
    frames as rendered (cached augmented views were an experiment that lost), so caches made
    when it could be more keep their key."""
    config = critic.config
    if critic.tower is None:
        raise ValueError(f"the {config.image_encoder!r} image encoder has no frozen part to cache")
    return {"tower": critic.tower.identity(), "tune_blocks": config.tower_tune_blocks,
            "image_size": render.width, "render": render.to_dict(), "views": 1, "format": 1}  # fmt: skip
