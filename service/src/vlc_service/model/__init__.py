"""The reward model: `Critic` (S_θ(v_1:t, c)) and its `ModelConfig`.

`ModelConfig` is torch-free; `Critic` and `window` load torch on first use, so a command can
parse its arguments (and answer `--help`) without it.
"""

from vlc_service.model.config import ModelConfig

__all__ = ["Critic", "ModelConfig", "window"]


def __getattr__(name: str):
    if name in ("Critic", "window"):
        from vlc_service.model import critic

        return getattr(critic, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
