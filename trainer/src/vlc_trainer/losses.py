"""The VLC training objective (paper eq. 1-3; docs/design.md).

In a batch, C captions each have one matching successful video (video i matches caption i)
and F failure videos follow as extra columns, so the score matrix is (C, C + F):

- contrastive: symmetric cross-entropy on the final-step scores. Caption -> video runs over
  all C + F videos (failures are negatives only); video -> caption runs over the C captions
  for the C successes (a failure has no caption to pick).
- ranking: mean over matched successes and steps of max(0, S_t - S_{t+1}): a successful
  video's score should not fall. Failures never enter it.
- failure rise (not in the paper, off by default: beta = 0): mean over failures, captions and
  steps of max(0, S_{t+1} - S_t): a failure's score should not climb under any caption. The
  ranking term alone teaches "later = higher" even on failures (docs/design.md); this is the
  experiment of holding them flat.
- rewind (ReWiND-style, off by default: gamma = 0): R rewound successes (`clips.rewound_indices`)
  follow the failures as extra columns. They are negatives of the contrastive term like the
  failures, and under their own caption the score must fall where time runs backwards:
  mean of max(0, S_{t+1} - S_t) over the rewound steps.
- dense rank (not in the paper, off by default: weight 0): under its own caption, a clip's
  score should order its frames as Meta-World's dense reward of the training episode does:
  mean of max(0, S_a - S_b) over frame pairs whose dense reward rose by more than `delta` from
  a to b (either way in time). It is privileged supervision of the training tasks only (no
  reward is read at evaluation or serving): it says where a failure stalls and a rewind falls
  back, which "later = higher" cannot.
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


def failure_rise_loss(failures: torch.Tensor) -> torch.Tensor:
    """failures (C, F, T): prefix scores of the failures under every caption -> mean rise."""
    if failures.shape[1] == 0:
        return failures.sum()  # () zero, still on the graph
    return F.relu(failures[..., 1:] - failures[..., :-1]).mean()  # () over C x F x (T - 1)


def rewind_loss(rewound: torch.Tensor, turns: torch.Tensor) -> torch.Tensor:
    """rewound (R, T): scores of rewound clips under their own caption; turns (R,): first backward
    frame -> mean rise over the backward steps (from the peak at turn - 1 onwards)."""
    if rewound.shape[0] == 0:
        return rewound.sum()  # () zero, still on the graph
    T = rewound.shape[1]
    rise = F.relu(rewound[:, 1:] - rewound[:, :-1])  # (R, T - 1): rise from t to t + 1
    backward = torch.arange(1, T, device=rewound.device) >= turns.unsqueeze(1)  # (R, T - 1): t + 1 >= turn
    return (rise * backward).sum() / backward.sum().clamp(min=1)  # ()


def dense_rank_loss(scores: torch.Tensor, rewards: torch.Tensor, delta: float) -> torch.Tensor:
    """scores (N, T) under each clip's own caption, rewards (N, T) dense reward at its frames ->
    mean of max(0, S_a - S_b) over the pairs (a, b) of a clip with reward_b - reward_a > delta."""
    if scores.shape[0] == 0:
        return scores.sum()  # () zero, still on the graph
    gain = rewards.unsqueeze(1) - rewards.unsqueeze(2)  # (N, T, T): reward_b - reward_a at [n, a, b]
    ordered = gain > delta  # (N, T, T): b is clearly further on than a
    drop = F.relu(scores.unsqueeze(2) - scores.unsqueeze(1))  # (N, T, T): S_a - S_b when positive
    return (drop * ordered).sum() / ordered.sum().clamp(min=1)  # ()


def vlc_loss(
    pair_scores: torch.Tensor,
    scale: torch.Tensor | float,
    alpha: float = ALPHA,
    beta: float = 0.0,
    gamma: float = 0.0,
    rewind_captions: list[int] | None = None,
    rewind_turns: list[int] | None = None,
    dense_weight: float = 0.0,
    dense_rewards: torch.Tensor | None = None,
    own_captions: list[int] | None = None,
    dense_delta: float = 0.05,
) -> dict[str, torch.Tensor]:
    """pair_scores (C, C + F + R, T) from `Critic.pairwise_scores` -> the loss and its parts.

    The last R columns are rewound clips of the successes of captions `rewind_captions`.
    For the dense-rank term, `dense_rewards` (C + F + R, T) is each clip's dense reward at its
    frames and `own_captions` (C + F + R,) the row of its own caption, -1 where the batch has none.
    """
    C, V, _ = pair_scores.shape  # captions, videos, frames
    R = len(rewind_captions or [])
    device = pair_scores.device
    contrastive, video_to_text = contrastive_loss(pair_scores[:, :, -1], scale)  # final step
    idx = torch.arange(C, device=device)
    ranking = ranking_loss(pair_scores[idx, idx])  # (C, T): the diagonal, successes only
    rise = failure_rise_loss(pair_scores[:, C : V - R])  # (C, F, T): the failure columns
    own = torch.tensor(rewind_captions or [], dtype=torch.long, device=device)  # (R,)
    rewound = pair_scores[own, torch.arange(V - R, V, device=device)]  # (R, T): under their own caption
    rewind = rewind_loss(rewound, torch.tensor(rewind_turns or [], dtype=torch.long, device=device))
    dense = pair_scores.sum() * 0  # () zero, still on the graph
    if dense_rewards is not None and own_captions is not None:
        rows = torch.tensor(own_captions, dtype=torch.long, device=device)  # (V,)
        cols = torch.nonzero(rows >= 0).squeeze(1)  # (N,): clips whose caption is in the batch
        dense = dense_rank_loss(pair_scores[rows[cols], cols], dense_rewards[cols].to(pair_scores), dense_delta)
    loss = contrastive + alpha * ranking + beta * rise + gamma * rewind + dense_weight * dense
    return {"loss": loss, "contrastive": contrastive, "video_to_text": video_to_text, "ranking": ranking,
            "failure_rise": rise, "rewind": rewind, "dense_rank": dense}  # fmt: skip
