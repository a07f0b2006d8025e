"""The frozen image tower as a graph, for serving: the same function with less overhead per frame.

The server runs the frozen bottom of the pretrained tower once per new frame, always on
frames of one size and with no gradients, so it may run it as:

- "trace": `torch.jit.trace` and `torch.jit.freeze` of the frozen part, made in about a
  second from one batch (the batch dimension stays free; the image size is fixed). The same
  ops, so the same numbers (tested); no Python per layer, and convolutions with their
  padding resolved at trace time.
- "compile": `torch.compile` on CUDA (Inductor's Triton kernels), with CUDA graphs
  ("reduce-overhead"): a graph replays one shape, so batches are padded to the next power of
  two, and a server that batches up to 64 frames records at most 7 graphs. The batch is
  compiled dynamic at warm-up (sizes 1, then 2), so no size compiles while serving. On a CPU
  it is refused: Inductor's C++ took 40 s for one static batch size on this machine, and the
  dynamic graph over 6 minutes without finishing (trace gives most of the gain at once).

Graphs are cached per process by (tower, cut, frame size, device, mode): a hot-swapped
checkpoint on the same tower reuses the graph instead of tracing or compiling it again.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable

import torch

from vlc_service.model.critic import Critic

Graph = Callable[[torch.Tensor], torch.Tensor]
MODES = ("eager", "trace", "compile")

_graphs: dict[tuple, Graph] = {}


def tower_graph(critic: Critic, mode: str, size: int) -> Graph | None:
    """The frozen part of `critic`'s tower run as `mode` on frames `size` px square (what its
    render spec makes): uint8 (N, S, S, 3) on its device -> frozen features; None for "eager" or
    a critic without a pretrained tower (its encoder is all trained)."""
    if mode not in MODES:
        raise ValueError(f"unknown graph mode {mode!r}; choose one of {MODES}")
    if mode == "eager" or critic.tower is None:
        return None
    tower, device = critic.tower, critic.device
    key = (tower.name, tower.identity()["sha256"], tower.cut, size, str(device), mode)  # the cut: is the top tuned
    if key not in _graphs:
        part = tower.frozen_part().to(device).eval()
        example = torch.zeros(2, size, size, 3, dtype=torch.uint8, device=device)  # (2, S, S, 3)
        _graphs[key] = traced(part, example) if mode == "trace" else compiled(part, device)
    return _graphs[key]


def traced(part: torch.nn.Module, example: torch.Tensor) -> Graph:
    # Expected warnings, silenced: the tracer notes that "same" padding is read from the frame
    # size (fixed by the checkpoint's render spec and part of the cache key, so a constant is
    # right), and this torch calls jit.freeze
    # deprecated in favour of torch.compile (which costs a minute at start; see "compile").
    with torch.inference_mode(), warnings.catch_warnings():
        warnings.simplefilter("ignore", torch.jit.TracerWarning)
        warnings.simplefilter("ignore", FutureWarning)
        return torch.jit.freeze(torch.jit.trace(part, example, check_trace=False))


def compiled(part: torch.nn.Module, device: torch.device) -> Graph:
    if device.type != "cuda":
        raise ValueError(
            f"--graph compile is for CUDA, not {device.type}: on a CPU Inductor compiles for minutes "
            "(one batch size 40 s, the dynamic graph over 6 min here); use --graph trace"
        )
    return PaddedBatches(torch.compile(part, mode="reduce-overhead"))


class PaddedBatches:
    """Calls `graph` on batches padded to the next power of two (with copies of the last frame),
    so that each padded size is one captured CUDA graph; returns the rows of the real frames.

    The output is copied out: a CUDA graph's next replay overwrites the buffer it returned."""

    def __init__(self, graph: Graph) -> None:
        self.graph = graph

    def __call__(self, images: torch.Tensor) -> torch.Tensor:
        n = len(images)
        size = 1 << max(n - 1, 0).bit_length()  # 1, 2, 4, 8, ...: the smallest power of two >= n
        if size > n:
            images = torch.cat([images, images[-1:].expand(size - n, *images.shape[1:])])  # (size, H, W, 3)
        return self.graph(images)[:n].clone()  # (n, ...)
