"""The reward model: `Critic` (S_θ(v_1:t, c)) and its `ModelConfig`."""

from vlc_service.model.config import ModelConfig
from vlc_service.model.critic import Critic, window

__all__ = ["Critic", "ModelConfig", "window"]
