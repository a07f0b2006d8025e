"""Caption-token tuning: a round that trains one offset per caption and nothing else.

Hardening every weight on a few tasks' mined episodes moves the scores of every other task too
(BENCHMARKS.md, "What costs the other tasks"); an anchor only trades one against the other. An
offset on the caption token (prompt tuning with one token, cf. Lester et al. 2021) changes what
the frozen transformer makes of the frames for that caption alone: a caption whose offset stays
at zero scores exactly as before, by construction rather than by a penalty.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable

import torch

from vlc_service.model import Critic


def with_tuned_captions(critic: Critic, captions: Iterable[str], adapter: str | None = None) -> Critic:
    """A copy of `critic` with its own tensors for each of `captions` (zero for new ones, kept for
    those it already has), every other weight frozen; `adapter` ("token" or "deep",
    `ModelConfig.caption_adapter`) by default the critic's own. A token critic made deep keeps its
    token offsets, and its new layer and head offsets start at zero, so it scores as before."""
    adapter = adapter or critic.config.caption_adapter
    if critic.config.caption_adapter == "deep" and adapter == "token":
        raise ValueError("a deep caption adapter cannot be tuned as a token one: its offsets would be dropped")
    names = tuple(sorted(set(critic.config.tuned_captions) | set(captions)))
    tuned = Critic(dataclasses.replace(critic.config, tuned_captions=names, caption_adapter=adapter)).to(critic.device)
    own = tuned.caption_parameters()
    state = {k: v for k, v in critic.state_dict().items() if k not in own}
    missing, unexpected = tuned.load_state_dict(state, strict=False)
    if set(missing) != set(own) or unexpected:
        raise RuntimeError(f"caption tuning: unexpected state {missing=} {unexpected=}")
    with torch.no_grad():
        for name, before in critic.caption_parameters().items():
            for caption, row in critic.caption_rows.items():
                own[name][tuned.caption_rows[caption]] = before[row]
    tuned.requires_grad_(False)
    for parameter in own.values():
        parameter.requires_grad_(True)
    return tuned.train(critic.training)


def trained_caption_parameters(critic: Critic, tune: str) -> list[torch.nn.Parameter]:
    """What `--tune` trains of a critic from `with_tuned_captions`: with "captions-deep" every
    per-caption tensor; with "captions" only the token offsets, on a deep critic too (its layer
    and head rows stay frozen as they are, so a token tuning of a deep checkpoint is one)."""
    own = critic.caption_parameters()
    if tune == "captions":
        for name, parameter in own.items():
            parameter.requires_grad_(name == "caption_offsets")
        own = {"caption_offsets": own["caption_offsets"]}
    elif tune != "captions-deep":
        raise ValueError(f"tune is captions or captions-deep here, got {tune!r}")
    return list(own.values())


def moved_captions(critic: Critic) -> set[str]:
    """The captions with a row that is not zero in any of the critic's per-caption tensors."""
    own = critic.caption_parameters()
    return {c for c, row in critic.caption_rows.items() if any(p[row].abs().sum() > 0 for p in own.values())}


def caption_state(critic: Critic) -> dict[str, torch.Tensor]:
    """A copy of the critic's per-caption tensors, by name: what `restore_untuned` puts back."""
    return {name: p.detach().clone() for name, p in critic.caption_parameters().items()}


def restore_untuned(critic: Critic, before: dict[str, torch.Tensor], captions: set[str]) -> None:
    """Put back the rows of `before` (`caption_state` before an optimizer step) of every caption not
    in `captions`: AdamW's momentum would otherwise keep moving a row tuned earlier."""
    if not before:
        return
    keep = torch.tensor([c not in captions for c in critic.config.tuned_captions], device=critic.device)  # (K,)
    with torch.no_grad():
        for name, parameter in critic.caption_parameters().items():
            parameter[keep] = before[name][keep]


def set_caption_rows(critic: Critic, captions: Iterable[str], state: dict[str, torch.Tensor] | None = None) -> None:
    """Set every per-caption tensor's row of each of `captions` to `state`'s (a state dict or
    `caption_state`), or to zero without one: that caption then scores as `state`'s critic did."""
    rows = [critic.caption_rows[c] for c in captions]
    if not rows:
        return
    with torch.no_grad():
        for name, parameter in critic.caption_parameters().items():
            parameter[rows] = 0.0 if state is None else state[name][rows].to(parameter.device)


def gate_record(margin: float, reverted: list[str]) -> dict[str, dict]:
    """What a checkpoint's `loop` records of the per-caption gate that made it (the rounds' own or
    scripts/caption_gate.py's): the margin and the captions it put back."""
    return {"caption_gate": {"margin": margin, "reverted": list(reverted)}}
