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


def with_tuned_captions(critic: Critic, captions: Iterable[str]) -> Critic:
    """A copy of `critic` with an offset for each of `captions` (zero for new ones, kept for those it
    already has), every other weight frozen."""
    names = tuple(sorted(set(critic.config.tuned_captions) | set(captions)))
    tuned = Critic(dataclasses.replace(critic.config, tuned_captions=names)).to(critic.device)
    state = {k: v for k, v in critic.state_dict().items() if k != "caption_offsets"}
    missing, unexpected = tuned.load_state_dict(state, strict=False)
    if missing != ["caption_offsets"] or unexpected:
        raise RuntimeError(f"caption tuning: unexpected state {missing=} {unexpected=}")
    with torch.no_grad():
        for caption, row in critic.caption_rows.items():
            tuned.caption_offsets[tuned.caption_rows[caption]] = critic.caption_offsets[row]
    tuned.requires_grad_(False)
    tuned.caption_offsets.requires_grad_(True)
    return tuned.train(critic.training)


def restore_untuned(critic: Critic, before: torch.Tensor, captions: set[str]) -> None:
    """Put back the offsets (rows of `before`, the table before an optimizer step) of every
    caption not in `captions`: AdamW's momentum would otherwise keep moving a row tuned earlier."""
    if critic.caption_offsets is None:
        return
    keep = torch.tensor([c not in captions for c in critic.config.tuned_captions], device=critic.device)  # (K,)
    with torch.no_grad():
        critic.caption_offsets[keep] = before[keep]
