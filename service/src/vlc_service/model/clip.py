"""CLIP as the critic's image tower and caption encoder, from weights the user has on disk.

The model is built by its own library, never re-implemented here: an open_clip directory
(`open_clip_config.json` beside its weights, the layout of open_clip's Hugging Face repos) is
built by `open_clip.create_model("local-dir:...")`, a transformers snapshot (`config.json` of
model_type "clip") by `CLIPModel.from_pretrained(local_files_only=True)`. Nothing is ever
downloaded. What this module adds is what the EfficientNet tower has: a frozen bottom whose
output the trainer caches, optionally a tuned copy of the top K transformer blocks, and the
weights' sha256 that a checkpoint records (`identity`), so a head is never served on features of
other weights.

Frames are uint8 (N, S, S, 3) as rendered; `LocalClip.pixels` resizes them to the model's input
size (bicubic, in torch, batch-free) and normalises them with the weights' own mean and std.
The libraries' PIL preprocessing resizes with Pillow's bicubic kernel, which differs slightly
(measured in tests/service/model/test_clip.py); the parity with the libraries is on the pixels.
"""

from __future__ import annotations

import copy
import functools
import hashlib
import json
import os
import pathlib

import torch
import torch.nn.functional as F
from torch import nn

from vlc_service.model.caption_cache import FROZEN_TEXT_CAPACITY, CaptionCache
from vlc_service.model.config import ModelConfig

LIBRARIES = ("open_clip", "transformers")
WEIGHT_SUFFIXES = (".safetensors", ".bin", ".pth")  # what open_clip and transformers look for in a directory
OPENAI_MEAN = (0.48145466, 0.4578275, 0.40821073)  # CLIP's pixel statistics, transformers' default
OPENAI_STD = (0.26862954, 0.26130258, 0.27577711)


class ClipError(ValueError):
    """A local CLIP directory that cannot be used; the message names the path."""


def library_of(path: pathlib.Path) -> str:
    """Which library's format `path` holds: open_clip_config.json -> open_clip, a CLIP config.json -> transformers."""
    if not path.is_dir():
        raise ClipError(f"{path}: no such CLIP directory (weights are never downloaded: give a local one)")
    if (path / "open_clip_config.json").is_file():
        return "open_clip"
    config = path / "config.json"
    if config.is_file():
        try:
            model_type = json.loads(config.read_text()).get("model_type")
        except (OSError, ValueError) as err:
            raise ClipError(f"{config} is not valid JSON: {err}") from err
        if model_type != "clip":
            raise ClipError(f"{config} is a {model_type!r} model, not a CLIP (model_type 'clip')")
        return "transformers"
    raise ClipError(f"{path} is not a local CLIP directory: it has neither open_clip_config.json (open_clip) "
                    "nor config.json (transformers)")  # fmt: skip


def weight_files(path: pathlib.Path) -> list[pathlib.Path]:
    files = sorted(p for p in path.iterdir() if p.suffix in WEIGHT_SUFFIXES and p.is_file())
    if not files:
        raise ClipError(f"{path} has no weights file ({', '.join('*' + s for s in WEIGHT_SUFFIXES)})")
    return files


@functools.cache
def _file_sha256(path: str, size: int, mtime_ns: int) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 24), b""):
            digest.update(block)
    return digest.hexdigest()


def weights_sha256(path: pathlib.Path) -> str:
    """sha256 of the directory's weights: the file's own when there is one (then comparable with a
    published hash), else of the sorted (name, sha256) lines of every weights file there (a
    snapshot holding several formats of the same weights is hashed whole: slower, still exact)."""
    shas = []
    for file in weight_files(path):
        stat = file.stat()
        shas.append((file.name, _file_sha256(str(file), stat.st_size, stat.st_mtime_ns)))
    if len(shas) == 1:
        return shas[0][1]
    return hashlib.sha256("".join(f"{name} {sha}\n" for name, sha in shas).encode()).hexdigest()


class LocalClip:
    """One CLIP directory, loaded once per process (`local_clip`), frozen, in eval mode.

    The parts the tower needs, the same for both libraries: `pixels` (frames -> the model's
    input), `embed` (pixels -> the tokens entering the first block), `blocks`, `pool` (the last
    block's tokens -> the projected image embedding), and `encode_text`.
    """

    def __init__(self, path: pathlib.Path) -> None:
        self.path = path
        self.library = library_of(path)
        self.sha256 = weights_sha256(path)  # also checks that there are weights
        os.environ.setdefault("HF_HUB_OFFLINE", "1")  # belt and braces: everything is local
        if self.library == "open_clip":
            self._load_open_clip()
        else:
            self._load_transformers()
        self.model.eval().requires_grad_(False)
        self._text_cache = CaptionCache(FROZEN_TEXT_CAPACITY)

    def _load_open_clip(self) -> None:
        try:
            import open_clip
        except ImportError:
            raise ClipError(f"{self.path} is an open_clip directory: install the clip extra "
                            "(pip install 'vlc-service[clip]')") from None  # fmt: skip
        name = f"local-dir:{self.path}"
        try:  # require_pretrained: a directory whose weights open_clip cannot find is an error, never a random tower
            self.model = open_clip.create_model(name, device="cpu", require_pretrained=True)
            self.tokenizer = open_clip.get_tokenizer(name)
        except (ValueError, RuntimeError, FileNotFoundError, KeyError) as err:
            raise ClipError(f"{self.path}: open_clip could not build it: {err}") from err
        visual = self.model.visual
        preprocess = open_clip.get_model_preprocess_cfg(self.model)
        size = preprocess.get("size", visual.image_size)
        self.image_size = int(size[0] if isinstance(size, (tuple, list)) else size)
        self.mean, self.std = tuple(preprocess["mean"]), tuple(preprocess["std"])
        with torch.no_grad():  # the width of its embedding, whatever the tower (ViT, ResNet, timm)
            self.embed_dim = int(self.model.encode_image(torch.zeros(1, 3, self.image_size, self.image_size)).shape[-1])
        self.blocks = getattr(getattr(visual, "transformer", None), "resblocks", None)  # None: not a ViT

    def _load_transformers(self) -> None:
        from transformers import CLIPModel

        try:  # float32 whatever the snapshot's dtype: the pixels and the critic are float32
            self.model = CLIPModel.from_pretrained(self.path, local_files_only=True, dtype=torch.float32)
        except (OSError, ValueError) as err:
            raise ClipError(f"{self.path}: transformers could not load it: {err}") from err
        self.tokenizer = None  # loaded on the first caption: a vision-only use needs no tokenizer files
        vision = self.model.vision_model
        self._vision = getattr(vision, "vision_model", vision)  # older transformers nest CLIPVisionTransformer
        self.image_size = int(self.model.config.vision_config.image_size)
        self.mean, self.std = self._transformers_statistics()
        self.embed_dim = int(self.model.config.projection_dim)
        self.blocks = self._vision.encoder.layers

    def _transformers_statistics(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        processor = self.path / "preprocessor_config.json"
        if not processor.is_file():
            return OPENAI_MEAN, OPENAI_STD
        try:
            data = json.loads(processor.read_text())
        except (OSError, ValueError) as err:
            raise ClipError(f"{processor} is not valid JSON: {err}") from err
        return tuple(data.get("image_mean", OPENAI_MEAN)), tuple(data.get("image_std", OPENAI_STD))

    def identity(self) -> dict[str, str]:
        """What a checkpoint records of the weights its head was trained on."""
        return {"name": "clip", "library": self.library, "sha256": self.sha256}

    def pixels(self, images: torch.Tensor) -> torch.Tensor:
        """uint8 (N, H, W, 3) -> the model's normalised input (N, 3, S, S), frame by frame."""
        if images.dtype != torch.uint8 or images.ndim != 4 or images.shape[-1] != 3:
            raise ValueError(f"expected uint8 frames (N, H, W, 3), got {images.dtype} {tuple(images.shape)}")
        x = images.permute(0, 3, 1, 2).float() / 255.0  # (N, 3, H, W) in [0, 1]
        S = self.image_size
        if x.shape[-2:] != (S, S):
            x = F.interpolate(x, size=(S, S), mode="bicubic", align_corners=False, antialias=True)  # (N, 3, S, S)
            x = x.clamp(0.0, 1.0)  # bicubic overshoots; the libraries' resize works on bytes
        mean = torch.tensor(self.mean, device=x.device).view(1, 3, 1, 1)
        std = torch.tensor(self.std, device=x.device).view(1, 3, 1, 1)
        return (x - mean) / std  # (N, 3, S, S)

    def image_embedding(self, pixels: torch.Tensor) -> torch.Tensor:
        """The library's own projected image embedding, unnormalised: (N, 3, S, S) -> (N, embed_dim)."""
        if self.library == "open_clip":
            return self.model.encode_image(pixels)  # (N, embed_dim)
        pooled = self._vision(pixel_values=pixels).pooler_output  # (N, hidden)
        return self.model.visual_projection(pooled)  # (N, embed_dim)

    def require_vit(self) -> None:
        if self.blocks is None:
            raise ClipError(f"{self.path}: its image tower is not a ViT, so only --model.tower-tune-blocks 0 works")
        if self.library == "open_clip":
            visual = self.model.visual
            if visual.attn_pool is not None or visual.pool_type != "tok" or visual.final_ln_after_pool:
                raise ClipError(f"{self.path}: tuning the top blocks needs class-token pooling "
                                f"(pool_type 'tok', no attention pool); this tower has {visual.pool_type!r}")  # fmt: skip

    def embed(self, pixels: torch.Tensor) -> torch.Tensor:
        """(N, 3, S, S) -> the tokens entering the first block (N, L, D): patches, class token, positions, pre-norm."""
        if self.library == "open_clip":
            return self.model.visual._embeds(pixels)  # (N, L, D)
        return self._vision.pre_layrnorm(self._vision.embeddings(pixels))  # (N, L, D)

    def head(self) -> tuple[nn.LayerNorm, nn.Module]:
        """The final norm and the projection (class token -> embedding), as (norm, projection) modules."""
        if self.library == "open_clip":
            visual = self.model.visual
            projection = nn.Linear(*visual.proj.shape, bias=False)
            projection.weight = nn.Parameter(visual.proj.detach().T.clone())  # (embed_dim, D)
            return visual.ln_post, projection
        return self._vision.post_layernorm, self.model.visual_projection

    def encode_text(self, captions: list[str]) -> torch.Tensor:
        """The library's own projected text embedding, unnormalised, cached per caption on the
        CPU (the model may sit on a GPU, moved there by the tower): (B, embed_dim) on the CPU."""
        return self._text_cache.get(captions, self._embed_text_cpu)  # (B, embed_dim)

    @torch.no_grad()
    def _embed_text_cpu(self, captions: list[str]) -> torch.Tensor:
        return self._embed_text(captions).cpu()  # (N, embed_dim)

    def _embed_text(self, captions: list[str]) -> torch.Tensor:
        device = next(self.model.parameters()).device
        if self.library == "open_clip":
            return self.model.encode_text(self.tokenizer(captions).to(device))  # (B, embed_dim)
        if self.tokenizer is None:
            from transformers import AutoTokenizer

            try:
                self.tokenizer = AutoTokenizer.from_pretrained(self.path, local_files_only=True)
            except (OSError, ValueError) as err:
                raise ClipError(f"{self.path}: no tokenizer for the clip text encoder: {err}") from err
        batch = self.tokenizer(captions, padding=True, truncation=True, max_length=77, return_tensors="pt")
        pooled = self.model.text_model(**{k: v.to(device) for k, v in batch.items()}).pooler_output  # (B, hidden)
        return self.model.text_projection(pooled)  # (B, embed_dim)


_clips: dict[pathlib.Path, LocalClip] = {}


def local_clip(path: str | os.PathLike[str]) -> LocalClip:
    """One shared LocalClip per directory per process (its weights are frozen)."""
    if not str(path):
        raise ClipError("the clip encoders need --model.clip-path, a local CLIP directory")
    key = pathlib.Path(path).expanduser().resolve()
    if key not in _clips:
        _clips[key] = LocalClip(key)
    return _clips[key]


def run_frozen_clip(clip: LocalClip, images: torch.Tensor, cut: int | None) -> torch.Tensor:
    """The frozen bottom: uint8 (N, H, W, 3) -> the image embedding (N, embed_dim) when nothing is
    tuned (`cut` None), else the tokens leaving block cut - 1 (N, L, D)."""
    pixels = clip.pixels(images)  # (N, 3, S, S)
    if cut is None:
        return clip.image_embedding(pixels)  # (N, embed_dim)
    return run_blocks(clip.library, clip.blocks[:cut], clip.embed(pixels))  # (N, L, D)


def run_blocks(library: str, blocks: nn.ModuleList, x: torch.Tensor) -> torch.Tensor:
    """Tokens (N, L, D) through `blocks` of `library`'s ViT (unmasked: every token sees every other)."""
    for block in blocks:
        x = block(x, attn_mask=None) if library == "open_clip" else block(x, attention_mask=None)  # (N, L, D)
        x = x if torch.is_tensor(x) else x[0]  # older transformers return a tuple
    return x  # (N, L, D)


class ClipFrozenPart(nn.Module):
    """`run_frozen_clip` as a module of its own, for the server to trace (graph.py)."""

    def __init__(self, tower: ClipTower) -> None:
        super().__init__()
        self.clip = local_clip(tower.path)
        self.model = self.clip.model  # registered, so .to(device) moves the weights
        self.cut = tower.cut if tower.tune_blocks else None

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return run_frozen_clip(self.clip, images, self.cut)  # (N, embed_dim) or (N, L, D)


class ClipTower(nn.Module):
    """A local CLIP's image tower: frozen, its embedding projected onto the critic's width, or
    with `tune_blocks` = k the tokens entering its top k blocks cached and trainable copies of
    those blocks, its final norm and its projection above them (they start as the library's,
    so the untrained tuned tower gives the frozen one's embedding). As with EfficientNet, the
    weights never enter a checkpoint: it records `identity` (library and sha256) instead."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.name, self.path, self.tune_blocks = "clip", config.clip_path, config.tower_tune_blocks
        clip = local_clip(self.path)
        self.library = clip.library
        if self.tune_blocks:
            clip.require_vit()
            if self.tune_blocks > len(clip.blocks):
                raise ClipError(f"{clip.path}: --model.tower-tune-blocks {self.tune_blocks}, "
                                f"but its image tower has {len(clip.blocks)} blocks")  # fmt: skip
        self.cut = (len(clip.blocks) if clip.blocks is not None else 0) - self.tune_blocks  # blocks [0, cut) are frozen
        if self.tune_blocks:  # trainable copies of the top blocks, the final norm and the projection
            norm, projection = clip.head()
            self.top_blocks = nn.ModuleList(copy.deepcopy(b).requires_grad_(True) for b in clip.blocks[self.cut :])
            self.top_norm = copy.deepcopy(norm).requires_grad_(True)
            self.top_projection = copy.deepcopy(projection).requires_grad_(True)
        self.proj = nn.Linear(clip.embed_dim, config.width)

    def tuned_parameters(self) -> list[nn.Parameter]:
        """The parameters that start pretrained (the tuned top), not the new projection."""
        if not self.tune_blocks:
            return []
        return [*self.top_blocks.parameters(), *self.top_norm.parameters(), *self.top_projection.parameters()]

    def identity(self) -> dict[str, str]:
        return local_clip(self.path).identity()

    def frozen_part(self) -> ClipFrozenPart:
        return ClipFrozenPart(self)

    @property
    def text_dim(self) -> int:
        return local_clip(self.path).embed_dim

    def encode_text(self, captions: list[str]) -> torch.Tensor:
        """The frozen text tower's embeddings (B, embed_dim), cached per caption (nothing trained)."""
        return local_clip(self.path).encode_text(captions)

    @torch.no_grad()
    def frozen(self, images: torch.Tensor) -> torch.Tensor:
        """uint8 (N, H, W, 3) -> (N, embed_dim), or (N, L, D) at the cut when the top is tuned."""
        clip = local_clip(self.path)
        clip.model.to(images.device)
        return run_frozen_clip(clip, images, self.cut if self.tune_blocks else None)

    def embedding(self, frozen: torch.Tensor) -> torch.Tensor:
        """Cached frozen features -> CLIP's image embedding (N, embed_dim), through the tuned top if any."""
        x = frozen.to(self.proj.weight.device).float()  # (N, embed_dim) or (N, L, D)
        if not self.tune_blocks:
            return x  # (N, embed_dim)
        x = run_blocks(self.library, self.top_blocks, x)  # (N, L, D)
        return self.top_projection(self.top_norm(x[:, 0]))  # (N, embed_dim): the class token, normed, projected

    def forward(self, frozen: torch.Tensor) -> torch.Tensor:
        return self.proj(self.embedding(frozen))  # (N, width)
