"""The VLC training objective (paper eq. 1-3; docs/design.md).

In a batch, C captions each have one matching successful video (video i matches caption i)
and F failure videos follow as extra columns, so the score matrix is (C, C + F):

- contrastive: symmetric cross-entropy on the final-step scores. Caption -> video runs over
  all C + F videos (failures are negatives only); video -> caption runs over the C captions
  for the C successes (a failure has no caption to pick).
- ranking: mean over matched successes and steps of max(0, S_t - S_{t+1}): a successful
  video's score should not fall. Failures never enter it.
- failure rise, measured and not trained on: mean over failures, captions and steps of
  max(0, S_{t+1} - S_t), how much failures' scores climb. The ranking term alone teaches
  "later = higher" even on failures (docs/design.md). Weighting it into the loss, rewound
  successes and a dense-reward ranking term were experiments that lost (models/README.md
  names the commit that last had them); the closed loop holds the policy's own failures flat
  instead (`vlc_trainer.loop`).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

ALPHA = 33.0  # the paper's ranking weight (App. C.1)


def contrastive_loss(final: torch.Tensor, scale: torch.Tensor | float) -> tuple[torch.Tensor, torch.Tensor]:
    """final (C, C + F): S(video j, caption i) at the last step -> (loss, video->text CE)."""
    C = final.shape[0]  # captions = matched successes
    logits = final * scale  # (C, C + F)
    targets = torch.arange(C, device=final.device)  # (C,): caption i matches video i
    text_to_video = F.cross_entropy(logits, targets)  # over successes and failures
    video_to_text = F.cross_entropy(logits[:, :C].T, targets)  # (C videos, C captions)
    return (text_to_video + video_to_text) / 2, video_to_text


def ranking_loss(matched: torch.Tensor) -> torch.Tensor:
    """matched (C, T): prefix scores of each success under its own caption -> mean hinge."""
    return F.relu(matched[:, :-1] - matched[:, 1:]).mean()  # () over C x (T - 1) pairs


def failure_rise(failures: torch.Tensor) -> torch.Tensor:
    """failures (C, F, T): prefix scores of the failures under every caption -> mean rise."""
    if failures.shape[1] == 0:
        return failures.sum()  # () zero, still on the graph
    return F.relu(failures[..., 1:] - failures[..., :-1]).mean()  # () over C x F x (T - 1)


def vlc_loss(pair_scores: torch.Tensor, scale: torch.Tensor | float, alpha: float = ALPHA) -> dict[str, torch.Tensor]:
    """pair_scores (C, C + F, T) from `Critic.pairwise_scores` -> the loss and its parts."""
    C = pair_scores.shape[0]  # captions = matched successes; the columns after them are failures
    contrastive, video_to_text = contrastive_loss(pair_scores[:, :, -1], scale)  # final step
    idx = torch.arange(C, device=pair_scores.device)
    ranking = ranking_loss(pair_scores[idx, idx])  # (C, T): the diagonal, successes only
    with torch.no_grad():
        rise = failure_rise(pair_scores[:, C:])  # (C, F, T) -> (): a diagnostic only
    loss = contrastive + alpha * ranking
    return {"loss": loss, "contrastive": contrastive, "video_to_text": video_to_text, "ranking": ranking,
            "failure_rise": rise}  # fmt: skip
