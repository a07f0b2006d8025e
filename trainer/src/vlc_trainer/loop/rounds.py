"""One round of the closed loop: fine-tune on offline + on-policy batches, measure, gate.

A round starts from the last published weights, takes `steps` optimizer steps (each on one
offline batch and one on-policy batch, `batches.py`), then measures:

- offline validation (`train.validate` on the offline data's validation split, never trained
  on): video->text cross-entropy and R@1 over the offline captions;
- on-policy ranking: P(a success's critic return > a failure's of the same caption), the
  return being the mean reward (score_t - score_0) over the episode's steps, as SAC sums it.
  Before = the round's starting (last published) weights rescoring the ring's episodes; after =
  the new weights on the same episodes (in sample: they were just trained on). The scores the
  server sent for the round's new episodes give `served_ranking_new` (out of sample).

The gate: the new weights are published only if offline R@1 stays within `gate_margin` of
the starting checkpoint's (a fixed reference, so small losses cannot pile up round after
round) and, with `gate_data`, selection on that held-out shared-scene data within
`gate_selection_margin` of the starting checkpoint's (`gate.py`: R@1 cannot see failures
scored up); otherwise the round's weights are dropped and the next round starts again from the
last published ones.

With `anchor` > 0 every step also holds the offline batch's scores to the starting
checkpoint's (a frozen copy scores the same batch): fine-tuning on a few tasks' mined episodes
otherwise drifts the scores of the tasks no round mined. Without `anchor_on_policy_captions`
only the rows of captions with no on-policy (mined) episode are held, so those captions' own
scores move freely.

With `tune="captions"` a round trains only an offset on each caption token, and only the rows of
the captions it has an on-policy failure of (`caption_tuning.py`): every other caption scores
exactly as the starting checkpoint. `tune="captions-deep"` trains the deep adapter's rows the
same way (an offset on each later layer's caption token and on the score head, per caption).
"""

from __future__ import annotations

import copy
import time
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from vlc_service.model import Critic
from vlc_service.model.scoring import clip_features, step_scores
from vlc_trainer.clips import Batch
from vlc_trainer.loop.batches import OnPolicyBatches
from vlc_trainer.loop.caption_tuning import caption_state, restore_untuned, set_caption_rows
from vlc_trainer.loop.gate import SelectionGate, captions_that_fell
from vlc_trainer.loop.ring import OnPolicyEpisode
from vlc_trainer.losses import vlc_loss
from vlc_trainer.train import PairScorer, validate


def returns_of(scores: np.ndarray) -> float:
    """The critic return per step of one episode: mean of score_t - score_0."""
    return float(np.mean(scores - scores[0]))


def ranking(episodes: list[OnPolicyEpisode], returns: list[float]) -> float | None:
    """P(success's return > failure's) over same-caption pairs (ties count half); None without a pair."""
    wins, pairs = 0.0, 0
    for caption in {e.record.caption for e in episodes}:
        ours = [(e.record.success, r) for e, r in zip(episodes, returns, strict=True) if e.record.caption == caption]
        good = np.array([r for s, r in ours if s])
        bad = np.array([r for s, r in ours if not s])
        if len(good) and len(bad):
            diff = good[:, None] - bad[None, :]  # (S, F)
            wins += float((diff > 0).sum() + 0.5 * (diff == 0).sum())
            pairs += diff.size
    return wins / pairs if pairs else None


@torch.no_grad()
def model_scores(critic: Critic, episodes: list[OnPolicyEpisode]) -> list[np.ndarray]:
    """Each episode's per-step scores (T + 1,) under `critic`, from its cached frozen features, as
    a server of `critic` would have sent them."""
    was_training = critic.training
    critic.eval()
    captions = sorted({e.record.caption for e in episodes})
    texts = dict(zip(captions, critic.encode_text(captions).split(1), strict=True)) if captions else {}  # each (1, D)
    out = []
    for e in episodes:
        feats = critic.frames_from_frozen(torch.from_numpy(e.episode.frozen).to(critic.device))  # (T + 1, W)
        out.append(step_scores(critic, texts[e.record.caption], feats).float().cpu().numpy())  # (T + 1,)
    critic.train(was_training)
    return out


def own_caption_rise(critic: Critic, batch: Batch, captions: list[str]) -> torch.Tensor:
    """Mean rise of each failure column's prefix score under its own caption (`captions`: each clip's)."""
    C, V = len(batch.captions), len(batch.ids)  # the failures are columns C..V-1
    if V == C:
        return torch.zeros((), device=critic.device)
    feats = clip_features(critic, torch.from_numpy(batch.videos[C:]))  # (n, T, W)
    text = critic.encode_text(captions[C:])  # (n, D)
    scores = critic.score(text, feats)  # (n, T)
    return F.relu(scores[:, 1:] - scores[:, :-1]).mean()  # ()


class RoundTrainer:
    """Holds the critic, its optimizer and the last published weights across rounds."""

    def __init__(self, critic: Critic, optimizer, offline_sampler, offline_store, offline_positives, val,
                 captions: list[str], settings, rng: np.random.Generator) -> None:  # fmt: skip
        self.critic, self.optimizer, self.rng, self.settings = critic, optimizer, rng, settings
        self.offline_sampler, self.offline_store = offline_sampler, offline_store
        self.offline_positives, self.val, self.captions = offline_positives, val, captions
        self.scorer = PairScorer(critic)
        self.published_state = copy.deepcopy(critic.state_dict())
        self.anchor_scorer = None
        if settings.anchor > 0:  # the starting checkpoint, frozen: what the anchor holds the offline scores to
            self.anchor_scorer = PairScorer(copy.deepcopy(critic).eval().requires_grad_(False))
        self.free_captions: set[str] = set()  # the captions whose offline scores the anchor leaves free
        self.round_captions: set[str] = set()  # the captions of the round's on-policy episodes
        self.gate = SelectionGate(critic, settings.gate_data, captions) if settings.gate_data else None
        self.reference = self.validate()  # the starting checkpoint's offline validation: the gate's fixed mark
        self.reference_captions = (  # each caption's own gate figures under the starting checkpoint
            self.gate.per_caption(critic, set(captions)) if settings.caption_gate_margin is not None else None)  # fmt: skip

    def validate(self) -> dict[str, float]:
        figures = validate(self.critic, self.offline_store, self.val, self.captions)
        if self.gate is not None:
            figures["gate_selection"] = self.gate(self.critic)
        return figures

    def _step(self, batches: OnPolicyBatches) -> dict[str, float]:
        s = self.settings
        offline = self.offline_sampler.sample()
        loss, parts = self._batch_loss(offline, s.alpha, anchored=True)
        on, own = batches.sample()
        on_loss, on_parts = self._batch_loss(on, s.alpha) if on.captions else (torch.zeros(()), {})
        rise = own_caption_rise(self.critic, on, own)
        total = loss + s.on_policy_weight * (on_loss + s.failure_rise * rise)
        self.optimizer.zero_grad(set_to_none=True)
        total.backward()
        before = caption_state(self.critic)  # each (K, ...)
        self.optimizer.step()
        restore_untuned(self.critic, before, self.round_captions)  # only the round's own captions' rows move
        return {"loss": total.item(), "offline": loss.item(), "on_policy": float(on_loss.detach()), "own_rise": rise.item(),
                **{f"on_{k}": v for k, v in on_parts.items()}, **{f"off_{k}": v for k, v in parts.items()}}  # fmt: skip

    def _batch_loss(self, batch: Batch, alpha: float, anchored: bool = False) -> tuple[torch.Tensor, dict[str, float]]:
        videos = torch.from_numpy(batch.videos).to(self.critic.device)
        anchored = anchored and self.anchor_scorer is not None
        # An anchored batch is scored without dropout: dropout alone moves the logits by about 2.5
        # (a mean squared difference of 6 against the frozen copy's), which the anchor would fight.
        self.critic.train(not anchored)
        pair_scores, scale = self.scorer(videos, batch.captions)  # (C, V, T), ()
        self.critic.train()
        losses = vlc_loss(pair_scores, scale, alpha)
        parts = {k: round(losses[k].item(), 5) for k in ("contrastive", "ranking")}
        loss = losses["loss"]
        if anchored:
            with torch.no_grad():
                held, held_scale = self.anchor_scorer(videos, batch.captions)  # (C, V, T), ()
            held_rows = torch.tensor([c not in self.free_captions for c in batch.captions])  # (C,)
            if held_rows.any():  # in the starting checkpoint's logit units: the learnt scale stays free
                anchor = F.mse_loss(pair_scores[held_rows] * held_scale, held[held_rows] * held_scale)  # ()
                loss = loss + self.settings.anchor * anchor
                parts["anchor"] = round(anchor.item(), 5)
        return loss, parts

    def run(self, episodes: list[OnPolicyEpisode], new: list[OnPolicyEpisode],
            wrong: set[str] | None = None) -> tuple[dict[str, Any], list]:  # fmt: skip
        """One round on the ring's `episodes` (`new`: those that arrived since the last round):
        (its log entry, the per-step scores (T + 1,) of `episodes` under the round's weights).
        `wrong`: the captions the round found something wrong with (default: those with a failure
        among `episodes`)."""
        s, started = self.settings, time.perf_counter()
        # the captions the round found something wrong with (an on-policy or mined failure): with
        # --tune captions only their offsets move, not those of captions it saw only succeed
        self.round_captions = (
            wrong if wrong is not None else {e.record.caption for e in episodes if not e.record.success}
        )
        if not s.anchor_on_policy_captions:
            self.free_captions = {e.record.caption for e in episodes}
        served = [returns_of(e.episode.scores) for e in new]
        before = [returns_of(x) for x in model_scores(self.critic, episodes)]
        batches = OnPolicyBatches(episodes, self.offline_positives, self.offline_store, self.rng,
                                  captions_per_batch=s.captions_per_batch, failures_per_batch=s.on_policy_failures,
                                  frames=self.critic.config.max_frames, p_on_policy=s.p_on_policy)  # fmt: skip
        self.critic.train()
        losses = [self._step(batches) for _ in range(s.steps_per_round)]
        reverted = self._caption_gate()
        after_scores = model_scores(self.critic, episodes)
        after = [returns_of(x) for x in after_scores]
        val = self.validate()
        drop = self.reference["val_r1"] - val["val_r1"]
        passed = not drop > s.gate_margin  # NaN (no validation successes) passes
        if self.gate is not None:
            passed = passed and not self.reference["gate_selection"] - val["gate_selection"] > s.gate_selection_margin
        if passed:
            self.published_state = copy.deepcopy(self.critic.state_dict())
        else:
            self.critic.load_state_dict(self.published_state)
        failures_new = [r for e, r in zip(new, served, strict=True) if not e.record.success]
        entry = {
            "episodes": len(episodes), "new_episodes": len(new),
            "new_successes": sum(e.record.success for e in new),
            "served_ranking_new": ranking(new, served),
            "ranking_before": ranking(episodes, before), "ranking_after": ranking(episodes, after),
            "served_failure_return_new": float(np.mean(failures_new)) if failures_new else None,
            "val_r1": val["val_r1"], "val_video_to_text": val["val_video_to_text"],
            "reference_val_r1": self.reference["val_r1"], "gate_passed": passed,
            **({"gate_selection": val["gate_selection"], "reference_gate_selection": self.reference["gate_selection"]}
               if self.gate is not None else {}),
            "anchor_last": losses[-1].get("off_anchor") if losses else None,
            "loss_first": losses[0]["loss"] if losses else None, "loss_last": losses[-1]["loss"] if losses else None,
            "own_rise_last": losses[-1]["own_rise"] if losses else None,
            **({"captions_reverted": reverted} if reverted is not None else {}),
            "train_s": round(time.perf_counter() - started, 2),
        }  # fmt: skip
        return entry, after_scores

    def _caption_gate(self) -> list[str] | None:
        """--caption-gate-margin: put back the round's start offset of each caption it tuned whose
        success VOC or selection on the gate data fell by more than the margin; those captions."""
        margin = self.settings.caption_gate_margin
        if self.reference_captions is None or not self.round_captions:
            return None if self.reference_captions is None else []
        now = self.gate.per_caption(self.critic, self.round_captions)
        reverted = captions_that_fell(self.reference_captions, now, margin)
        set_caption_rows(self.critic, reverted, self.published_state)  # the round's start
        return reverted
