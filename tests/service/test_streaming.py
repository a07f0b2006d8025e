"""The streaming scorer without a bus: cached features give the offline numbers, bad steps are refused."""

import numpy as np
import pytest
import torch

from vlc_client.proto import ErrorCode
from vlc_client.render_spec import RenderSpec
from vlc_service.checkpoint_files import CheckpointConfig
from vlc_service.model import Critic, ModelConfig
from vlc_service.model.critic import window
from vlc_service.streaming import Limits, LoadedModel, Rejected, Scored, StepInput, StreamingScorer

CAPTION = "open the drawer"
TINY = CheckpointConfig(model=ModelConfig.tiny(), render=RenderSpec(width=32, height=32))


def tiny(seed=0, version="vlc-tiny0"):
    torch.manual_seed(seed)
    return LoadedModel(Critic(ModelConfig.tiny()), version, TINY)


def video(n, seed=0, size=32):
    return np.random.default_rng(seed).integers(0, 256, (n, size, size, 3), dtype=np.uint8)


def offline(model: LoadedModel, frames: np.ndarray, caption: str) -> np.ndarray:
    """The reference: at every step, the whole 12-frame window through the full model."""
    with torch.no_grad():
        out = []
        for t in range(len(frames)):
            clip = torch.from_numpy(frames[window(t, 12)]).unsqueeze(0)  # (1, 12, H, W, 3)
            out.append(model.model(clip, [caption])[0, -1].item())
    return np.array(out)


def steps(frames, episode="e0", actor="a0", caption=CAPTION, start=0):
    return [StepInput(actor, episode, start + t, caption, f) for t, f in enumerate(frames)]


def test_streamed_scores_equal_offline_scoring_of_the_same_window():
    model, frames = tiny(), video(30)
    scorer = StreamingScorer(model)
    streamed = [scorer.process([item])[0] for item in steps(frames)]
    assert all(isinstance(o, Scored) for o in streamed)
    expected = offline(model, frames, CAPTION)
    np.testing.assert_allclose([o.score for o in streamed], expected, atol=1e-5)
    np.testing.assert_allclose([o.reward for o in streamed], expected - expected[0], atol=1e-5)
    np.testing.assert_allclose(model.score_video(frames, CAPTION), expected, atol=1e-5)


def test_a_batch_mixing_episodes_and_consecutive_steps_equals_one_by_one():
    model = tiny()
    a, b = video(14, seed=1), video(14, seed=2)
    one_by_one = StreamingScorer(model)
    alone = [one_by_one.process([i])[0].score for i in steps(a, "a") + steps(b, "b", caption="push the button")]
    batched = StreamingScorer(model)
    items = [x for pair in zip(steps(a, "a"), steps(b, "b", caption="push the button"), strict=False) for x in pair]
    together = {(o_i.episode_id, o_i.step): o.score for o_i, o in zip(items, batched.process(items), strict=False)}
    assert [together[("a", t)] for t in range(14)] == pytest.approx(alone[:14], abs=1e-5)
    assert [together[("b", t)] for t in range(14)] == pytest.approx(alone[14:], abs=1e-5)


def test_a_deep_caption_adapter_streams_as_it_scores_offline_beside_an_untuned_caption():
    """The deep adapter's caption code (token + its own layer and head offsets) through the
    server's caption cache and batched windows gives the offline scores, for its caption and for
    an untuned one in the same batch."""
    import dataclasses

    torch.manual_seed(0)
    config = dataclasses.replace(ModelConfig.tiny(), tuned_captions=(CAPTION,), caption_adapter="deep")
    critic = Critic(config).eval()
    with torch.no_grad():
        for parameter in critic.caption_parameters().values():
            parameter.normal_()
    model = LoadedModel(critic, "vlc-deep", dataclasses.replace(TINY, model=config))
    a, b = video(14, seed=1), video(14, seed=2)
    items = [x for pair in zip(steps(a, "a"), steps(b, "b", caption="push the button"), strict=True) for x in pair]
    scored = {
        (i.episode_id, i.step): o.score for i, o in zip(items, StreamingScorer(model).process(items), strict=True)
    }
    np.testing.assert_allclose([scored[("a", t)] for t in range(14)], offline(model, a, CAPTION), atol=1e-5)
    np.testing.assert_allclose([scored[("b", t)] for t in range(14)], offline(model, b, "push the button"), atol=1e-5)


def test_each_step_costs_one_image_encoder_pass():
    model, frames = tiny(), video(20)
    calls = []
    encode = model.model.encode_frames
    model.model.encode_frames = lambda x: (calls.append(len(x)), encode(x))[1]
    scorer = StreamingScorer(model)
    for item in steps(frames):
        scorer.process([item])
    assert calls == [1] * 20


@pytest.mark.parametrize(
    "bad, code",
    [
        (dict(step=3), ErrorCode.ERROR_CODE_STEP_GAP),
        (dict(step=1), ErrorCode.ERROR_CODE_STEP_ORDER),
        (dict(caption="close the drawer"), ErrorCode.ERROR_CODE_CAPTION_CHANGED),
        (dict(caption=""), ErrorCode.ERROR_CODE_MISSING_CAPTION),
        (dict(frame=np.zeros((16, 16, 3), np.uint8)), ErrorCode.ERROR_CODE_BAD_IMAGE),
        (dict(episode_id="never-started"), ErrorCode.ERROR_CODE_UNKNOWN_EPISODE),
    ],
)
def test_a_bad_step_is_rejected_and_leaves_the_episode_as_it_was(bad, code):
    model, frames = tiny(), video(4)
    scorer = StreamingScorer(model)
    first = scorer.process(steps(frames[:2]))
    fields = dict(actor_id="a0", episode_id="e0", step=2, caption=CAPTION, frame=frames[2]) | bad
    (outcome,) = scorer.process([StepInput(**fields)])
    assert isinstance(outcome, Rejected) and outcome.code == code and outcome.message
    (next_step,) = scorer.process(steps(frames[2:3], start=2))  # the episode goes on as if nothing happened
    reference = StreamingScorer(model).process(steps(frames[:3]))
    assert next_step.score == pytest.approx(reference[2].score, abs=1e-6) and first[0].reward == 0


def test_episode_end_frees_its_state_and_a_late_step_says_why():
    scorer = StreamingScorer(tiny())
    items = steps(video(3))
    items[-1] = StepInput(**{**items[-1].__dict__, "last": True})
    assert all(isinstance(o, Scored) for o in scorer.process(items))
    assert scorer.live_episodes == 0
    (late,) = scorer.process(steps(video(1), start=3))
    assert late.code == ErrorCode.ERROR_CODE_UNKNOWN_EPISODE and "ended at step 2" in late.message


def test_idle_episodes_are_evicted_after_the_ttl():
    now = [0.0]
    scorer = StreamingScorer(tiny(), Limits(episode_ttl_s=10), clock=lambda: now[0])
    scorer.process(steps(video(2)))
    now[0] = 5.0
    assert scorer.evict_idle() == 0
    now[0] = 11.0
    assert scorer.evict_idle() == 1 and scorer.live_episodes == 0
    (late,) = scorer.process(steps(video(1), start=2))
    assert late.code == ErrorCode.ERROR_CODE_UNKNOWN_EPISODE and "evicted" in late.message


def test_the_episode_cap_answers_with_an_error_not_an_oom():
    scorer = StreamingScorer(tiny(), Limits(max_episodes=2))
    outcomes = scorer.process([steps(video(1), episode=f"e{i}")[0] for i in range(3)])
    assert [type(o) for o in outcomes] == [Scored, Scored, Rejected]
    assert outcomes[2].code == ErrorCode.ERROR_CODE_TOO_MANY_EPISODES


class PoisonedCritic(Critic):
    """A real tiny critic whose image encoder returns NaN for frames whose first pixel is (1, 2, 3)."""

    def encode_frames(self, images):
        feats = super().encode_frames(images)  # (N, W)
        poisoned = (images[:, 0, 0] == torch.tensor([1, 2, 3], dtype=torch.uint8)).all(dim=1)  # (N,)
        return torch.where(poisoned[:, None], torch.full_like(feats, float("nan")), feats)


def test_a_nan_producing_frame_is_rejected_and_the_episode_can_resend_that_step():
    torch.manual_seed(0)
    model = LoadedModel(PoisonedCritic(ModelConfig.tiny()), "vlc-poison", TINY)
    frames = video(4)
    poisoned = frames[2].copy()
    poisoned[0, 0] = (1, 2, 3)
    scorer = StreamingScorer(model)
    batch = steps(frames[:2]) + [
        StepInput("a0", "e0", 2, CAPTION, poisoned),
        StepInput("a0", "e0", 3, CAPTION, frames[3]),
    ]
    outcomes = scorer.process(batch)
    assert [type(o) for o in outcomes] == [Scored, Scored, Rejected, Rejected]
    assert outcomes[2].code == ErrorCode.ERROR_CODE_NON_FINITE and "send step 2 again" in outcomes[2].message
    assert outcomes[3].code == ErrorCode.ERROR_CODE_STEP_GAP
    # The same batch may carry the step again: it is then scored as if sent alone.
    resent = scorer.process(steps(frames[2:4], start=2) + [StepInput("a0", "e0", 2, CAPTION, frames[2])])
    reference = StreamingScorer(model).process(steps(frames))
    assert [o.score for o in resent[:2]] == pytest.approx([o.score for o in reference[2:]], abs=1e-6)
    assert resent[2].code == ErrorCode.ERROR_CODE_STEP_ORDER


def test_a_swap_serves_new_episodes_and_running_ones_keep_their_model():
    old, new = tiny(0, "vlc-old"), tiny(1, "vlc-new")
    scorer = StreamingScorer(old)
    scorer.process(steps(video(2), episode="running"))
    scorer.swap(new)
    outcomes = scorer.process(steps(video(1), episode="running", start=2) + steps(video(1), episode="fresh"))
    assert [o.model_version for o in outcomes] == ["vlc-old", "vlc-new"]
