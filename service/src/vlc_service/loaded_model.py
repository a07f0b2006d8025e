"""A model ready to serve (`LoadedModel`): weights, version, config, cached caption tokens,
and how it runs (the tower as a traced or compiled graph, bf16 autocast). The streaming
scorer, the score queryable and the closed loop's episodes all go through it."""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
import torch

from vlc_service.checkpoint_files import CheckpointConfig
from vlc_service.model import Critic
from vlc_service.model.feature_spec import feature_spec
from vlc_service.model.graph import tower_graph
from vlc_service.model.scoring import CaptionTokens, step_scores
from vlc_service.settings import Inference

EAGER = Inference(graph="eager")
"""What a LoadedModel runs as unless told: the plain modules (the server's default, --graph, is trace)."""


class LoadedModel:
    """A model ready to serve: weights, version, config.json, a cache of caption tokens, and how
    it runs (`Inference`: the tower as a traced or compiled graph, bf16 autocast)."""

    def __init__(
        self,
        model: Critic,
        version: str,
        config: CheckpointConfig,
        captions: int = 1024,
        inference: Inference = EAGER,
    ) -> None:
        self.model = model.eval()
        self.version = version
        self.config = config  # its render spec says the frames it takes
        self.inference = inference
        self._captions = CaptionTokens(self.model, captions)  # the score queryable and the batch worker share it
        self._tower_graph = tower_graph(self.model, inference.graph, self.frame_size)  # None: runs eagerly

    @property
    def frame_size(self) -> int:
        """Frames are square, this many pixels: what the checkpoint's render spec makes."""
        return self.config.render.width

    @property
    def frames(self) -> int:
        return self.model.config.max_frames

    @property
    def device(self) -> torch.device:
        return self.model.device

    def _autocast(self):
        return torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.inference.bf16)

    @torch.inference_mode()
    def encode_frames(self, frames: torch.Tensor) -> torch.Tensor:
        """uint8 frames (N, H, W, 3) -> float32 features (N, width) on the model's device."""
        frames = frames.to(self.device, non_blocking=True)  # (N, H, W, 3)
        with self._autocast():
            if self._tower_graph is None:
                return self.model.encode_frames(frames).float()  # (N, width)
            return self.model.frames_from_frozen(self._tower_graph(frames)).float()  # (N, width)

    @torch.inference_mode()
    def encode_frames_keeping(self, frames: torch.Tensor) -> tuple[torch.Tensor, np.ndarray]:
        """As encode_frames, and the frozen tower's features too: (N, width), (N, ...) float16 on the CPU."""
        frames = frames.to(self.device, non_blocking=True)  # (N, H, W, 3)
        with self._autocast():
            frozen = self._tower_graph(frames) if self._tower_graph is not None else self.model.encode_frozen(frames)
            feats = self.model.frames_from_frozen(frozen).float()  # (N, width)
        return feats, frozen.to("cpu", torch.float16).numpy()  # (N, width), (N, ...)

    @functools.cached_property
    def feature_spec(self) -> dict[str, Any] | None:
        """What the frozen features are (model.feature_spec); None for a model without a frozen tower."""
        if self.model.tower is None:
            return None
        return feature_spec(self.model, self.config.render)

    @torch.inference_mode()
    def score_windows(self, tokens: torch.Tensor, windows: torch.Tensor) -> torch.Tensor:
        """Caption codes (B, code_width) and feature windows (B, F, width) -> float32 S at the last frame (B,)."""
        with self._autocast():
            return self.model.score(tokens, windows)[:, -1].float()  # (B,)

    @torch.inference_mode()
    def warm_up(self) -> None:
        """Run each part once: loads the text encoder (seconds, for MiniLM) and torch's kernels,
        and compiles a compiled tower for batches of 1 and 2 (a dynamic batch size from then on).

        It warms up on a training caption, which a checkpoint's caption table already holds
        (then MiniLM itself stays unloaded until a caption outside the table arrives)."""
        size = self.frame_size
        for n in (1, 2):
            feats = self.encode_frames(torch.zeros(n, size, size, 3, dtype=torch.uint8))  # (n, width)
        text = self.caption_tokens((list(self.config.captions) or ["warm up"])[:1])  # (1, code_width)
        self.score_windows(text, feats[:1].unsqueeze(1).expand(1, self.frames, -1))  # (1,)

    @torch.inference_mode()
    def caption_tokens(self, captions: list[str]) -> torch.Tensor:
        """Caption codes (B, code_width: Critic.encode_text), each caption encoded once and kept (LRU-bounded)."""
        return self._captions(captions)  # (B, code_width)

    @torch.inference_mode()
    def score_video(self, frames: np.ndarray, caption: str, chunk: int = 64) -> np.ndarray:
        """Per-step scores (T,) of a whole video (T, H, W, 3): what streaming would give at each step."""
        feats = torch.cat(
            [self.encode_frames(torch.from_numpy(frames[i : i + chunk])) for i in range(0, len(frames), chunk)]
        )  # (T, width)
        text = self.caption_tokens([caption])  # (1, code_width)
        with self._autocast():
            return step_scores(self.model, text, feats, chunk).float().cpu().numpy()  # (T,)
