"""Streaming scoring: per-episode state and batched model calls, with no bus in sight.

For every live (actor, episode) the scorer keeps the image feature of each frame seen so
far (never the frames) and the caption's embedding. At step t the critic sees the F-index
window linspace(0, t, F) of those cached features (F: the model's max_frames, 12 for the
shipped models), so a step costs one image-encoder pass for the new frame and one aggregator
pass, never F image-encoder passes:

    score_t  = S(feats[window(t, F)], caption)[last]
    reward_t = score_t - score_0

`process` takes a batch of observations from any number of episodes (several steps of one
episode may share a batch), runs one image-encoder call and one aggregator call per model
version, and returns one outcome per observation, in order. An observation that gets an
error leaves its episode exactly as it was, so the actor may send that step again.
Model calls run under torch.inference_mode (a few percent faster than no_grad on the CPU),
through `LoadedModel`, which runs the tower as a graph and under autocast as its `Inference`
says (model/graph.py). Cached features stay on the model's device, so on a GPU a step moves
one frame in and one score out.
"""

from __future__ import annotations

import collections
import dataclasses
import time

import numpy as np
import torch

from vlc_client.proto import ErrorCode
from vlc_service.episodes import EpisodeTrail, FinishedEpisode, finish
from vlc_service.loaded_model import EAGER, LoadedModel  # noqa: F401  (re-exported)
from vlc_service.model.scoring import window_of
from vlc_service.settings import Inference, Limits  # noqa: F401  (re-exported)


class FeatureBuffer:
    """The features of one episode's frames, (n, width), in a buffer on the model's device that
    doubles as it fills."""

    def __init__(self, width: int, capacity: int = 64, device: torch.device | str = "cpu") -> None:
        self._data = torch.empty(capacity, width, device=device)  # (capacity, width)
        self.n = 0

    def append(self, feats: torch.Tensor) -> None:
        while self.n + len(feats) > len(self._data):
            grown = self._data.new_empty(2 * len(self._data), self._data.shape[1])  # (2 * capacity, width)
            grown[: self.n] = self._data[: self.n]
            self._data = grown
        self._data[self.n : self.n + len(feats)] = feats
        self.n += len(feats)

    def truncate(self, n: int) -> None:
        self.n = min(self.n, n)

    def take(self, indices: list[int]) -> torch.Tensor:
        return self._data[indices]  # (len(indices), width)

    @property
    def nbytes(self) -> int:
        return self._data.element_size() * self._data.nelement()


@dataclasses.dataclass
class LiveEpisode:
    """The scorer's state of one episode being streamed: its caption token and frame features."""

    actor_id: str
    episode_id: str
    caption: str
    model: LoadedModel
    """The model this episode started on; it finishes on it, whatever is swapped in meanwhile."""
    tokens: torch.Tensor
    """The caption code (code_width,): its token, and its own offsets with the deep adapter."""
    feats: FeatureBuffer
    next_step: int = 0
    score0: float = 0.0
    last_seen: float = 0.0
    trail: EpisodeTrail | None = None
    """Kept for the closed loop (the scorer's keep_episodes): frozen features, scores, success."""


@dataclasses.dataclass(frozen=True)
class StepInput:
    """One decoded observation."""

    actor_id: str
    episode_id: str
    step: int
    caption: str
    frame: np.ndarray
    """(H, W, 3) uint8."""
    last: bool = False
    success: bool | None = None
    """The actor's success flag, when it sent one (the live view marks it; scoring ignores it)."""


@dataclasses.dataclass(frozen=True)
class Scored:
    score: float
    reward: float
    model_version: str


@dataclasses.dataclass(frozen=True)
class Rejected:
    code: int
    """An ErrorCode value."""
    message: str


Outcome = Scored | Rejected


class StreamingScorer:
    """Live episodes and their cached features; `process` scores a batch of observations."""

    def __init__(
        self, model: LoadedModel, limits: Limits = Limits(), clock=time.monotonic, keep_episodes: bool = False
    ) -> None:
        self.model = model
        self.limits = limits
        self.clock = clock
        self.keep_episodes = keep_episodes
        """Keep each episode's trail and hand complete episodes over in `finished`."""
        self.finished: collections.deque[FinishedEpisode] = collections.deque()
        """Complete episodes (with keep_episodes) not yet taken; at most 64, the oldest dropped."""
        self.finished_dropped = 0
        self.episodes: dict[tuple[str, str], LiveEpisode] = {}
        # Why recently gone episodes went, so a late step gets a useful message.
        self._gone: collections.OrderedDict[tuple[str, str], str] = collections.OrderedDict()

    def swap(self, model: LoadedModel) -> None:
        """Serve new episodes with `model`; running ones keep theirs."""
        self.model = model

    @property
    def live_episodes(self) -> int:
        return len(self.episodes)

    def feature_bytes(self) -> int:
        return sum(e.feats.nbytes for e in self.episodes.values())

    def evict_idle(self) -> int:
        now = self.clock()
        idle = [k for k, e in self.episodes.items() if now - e.last_seen > self.limits.episode_ttl_s]
        for key in idle:
            self._forget(key, f"evicted after {self.limits.episode_ttl_s:g} s without an observation")
        return len(idle)

    def _forget(self, key: tuple[str, str], why: str) -> None:
        self.episodes.pop(key, None)
        self._gone[key] = why
        while len(self._gone) > 4096:
            self._gone.popitem(last=False)

    def _admit(self, item: StepInput) -> LiveEpisode | Rejected:
        """Check `item` against its episode's state; on success the episode expects the next step."""
        key = (item.actor_id, item.episode_id)
        if not item.caption:
            return Rejected(ErrorCode.ERROR_CODE_MISSING_CAPTION, "the observation has no caption")
        if len(item.caption) > self.limits.max_caption_chars:
            return Rejected(
                ErrorCode.ERROR_CODE_BAD_REQUEST,
                f"caption of {len(item.caption)} characters; at most {self.limits.max_caption_chars}",
            )
        episode = self.episodes.get(key)
        if episode is None:
            if item.step != 0:
                why = self._gone.get(key, "it never started (no step 0)")
                return Rejected(
                    ErrorCode.ERROR_CODE_UNKNOWN_EPISODE,
                    f"step {item.step} of unknown episode {item.episode_id!r}: {why}",
                )
            if len(self.episodes) >= self.limits.max_episodes:
                return Rejected(
                    ErrorCode.ERROR_CODE_TOO_MANY_EPISODES,
                    f"{len(self.episodes)} episodes are live, the server's cap (--max-episodes); "
                    "end episodes (last=true) or retry later",
                )
            model = self.model
            size = model.frame_size
            if item.frame.shape != (size, size, 3):
                return self._bad_size(item, size)
            episode = LiveEpisode(
                item.actor_id,
                item.episode_id,
                item.caption,
                model,
                model.caption_tokens([item.caption])[0],  # (code_width,)
                FeatureBuffer(model.model.config.width, device=model.device),
                trail=EpisodeTrail() if self.keep_episodes and model.feature_spec is not None else None,
            )
            self.episodes[key] = episode
            self._gone.pop(key, None)
        else:
            if item.step < episode.next_step:
                return Rejected(
                    ErrorCode.ERROR_CODE_STEP_ORDER,
                    f"step {item.step} of episode {item.episode_id!r} repeats or comes after step "
                    f"{episode.next_step - 1}; expected step {episode.next_step}",
                )
            if item.step > episode.next_step:
                return Rejected(
                    ErrorCode.ERROR_CODE_STEP_GAP,
                    f"step {item.step} of episode {item.episode_id!r} skips steps; expected step {episode.next_step}",
                )
            if item.caption != episode.caption:
                return Rejected(
                    ErrorCode.ERROR_CODE_CAPTION_CHANGED,
                    f"caption changed mid-episode from {episode.caption!r} to {item.caption!r}; "
                    "start a new episode for a new task",
                )
            size = episode.model.frame_size
            if item.frame.shape != (size, size, 3):
                return self._bad_size(item, size)
            if item.step >= self.limits.max_episode_steps:
                return Rejected(
                    ErrorCode.ERROR_CODE_BAD_REQUEST,
                    f"episode {item.episode_id!r} reached the cap of {self.limits.max_episode_steps} steps",
                )
        episode.next_step = item.step + 1
        episode.last_seen = self.clock()
        return episode

    @staticmethod
    def _bad_size(item: StepInput, size: int) -> Rejected:
        h, w = item.frame.shape[:2]
        return Rejected(ErrorCode.ERROR_CODE_BAD_IMAGE, f"image is {h}x{w}; the model takes {size}x{size} rgb8 frames")

    @torch.inference_mode()
    def process(self, items: list[StepInput]) -> list[Outcome]:
        """One outcome per item, in order: a score and reward, or the reason it was rejected.

        The batch runs in rounds that hold at most one step per episode, so the outcome of
        every item is what it would be had the items come one by one (a rejected step can be
        sent again in the same batch), and each round is one model call across streams.
        """
        outcomes: list[Outcome] = []
        round_: list[StepInput] = []
        in_round: set[tuple[str, str]] = set()
        for item in items:
            key = (item.actor_id, item.episode_id)
            if key in in_round:
                outcomes += self._round(round_)
                round_, in_round = [], set()
            round_.append(item)
            in_round.add(key)
        return outcomes + self._round(round_)

    def _round(self, items: list[StepInput]) -> list[Outcome]:
        outcomes: list[Outcome | None] = [None] * len(items)
        by_model: dict[int, list[tuple[int, LiveEpisode]]] = collections.defaultdict(list)
        for i, item in enumerate(items):
            verdict = self._admit(item)
            if isinstance(verdict, Rejected):
                outcomes[i] = verdict
            else:
                by_model[id(verdict.model)].append((i, verdict))
        for group in by_model.values():
            self._score_group(items, group, outcomes)
        for item, outcome in zip(items, outcomes, strict=True):
            if item.last and isinstance(outcome, Scored):
                self._hand_over(self.episodes.get((item.actor_id, item.episode_id)))
                self._forget((item.actor_id, item.episode_id), f"it ended at step {item.step}")
        return outcomes  # type: ignore[return-value]

    def _hand_over(self, episode: LiveEpisode | None) -> None:
        if episode is None or episode.trail is None:
            return
        if len(self.finished) >= 64:
            self.finished.popleft()
            self.finished_dropped += 1
        model = episode.model
        self.finished.append(finish(episode.actor_id, episode.episode_id, episode.caption, model.version,
                                    episode.trail, model.feature_spec))  # fmt: skip

    def _score_group(self, items: list[StepInput], group: list[tuple[int, LiveEpisode]], outcomes: list) -> None:
        """Score one step each of several episodes that share a model: one encoder and one aggregator call."""
        model = group[0][1].model
        frames = torch.from_numpy(np.stack([items[i].frame for i, _ in group]))  # (N, H, W, 3)
        frozen = None
        if any(e.trail is not None for _, e in group):  # the loop's episodes: the frozen features too
            feats, frozen = model.encode_frames_keeping(frames)  # (N, width), (N, ...) float16 on the CPU
        else:
            feats = model.encode_frames(frames)  # (N, width) on the model's device: one pass per new frame
        finite = torch.isfinite(feats).all(dim=1).tolist()  # N flags (one device sync)
        kept = []
        for row, (i, episode) in enumerate(group):
            if finite[row]:
                episode.feats.append(feats[row : row + 1])
                kept.append((i, episode))
            else:
                outcomes[i] = self._roll_back(episode, items[i].step, "the image encoder gave a non-finite feature")
        if not kept:
            return
        windows = torch.stack([e.feats.take(window_of(items[i].step, model.frames)) for i, e in kept])  # (B, 12, W)
        tokens = torch.stack([e.tokens for _, e in kept])  # (B, W)
        scores = model.score_windows(tokens, windows).cpu().tolist()  # B floats: S at step t
        rows = {i: row for row, (i, _) in enumerate(group)} if frozen is not None else {}
        for (i, episode), score in zip(kept, scores, strict=True):
            step = items[i].step
            if not np.isfinite(score):
                outcomes[i] = self._roll_back(episode, step, "the critic gave a non-finite score")
                continue
            if step == 0:
                episode.score0 = score
            if episode.trail is not None:
                episode.trail.add(step, frozen[rows[i]], score, items[i].success)
            outcomes[i] = Scored(score, score - episode.score0, model.version)

    @staticmethod
    def _roll_back(episode: LiveEpisode, step: int, why: str) -> Rejected:
        """Undo the admission of `step`: the episode expects it again, with another frame."""
        episode.next_step = step
        episode.feats.truncate(step)
        return Rejected(ErrorCode.ERROR_CODE_NON_FINITE, f"{why} for step {step}; send step {step} again")
