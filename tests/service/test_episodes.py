"""The closed loop's episodes: the scorer keeps each frame's frozen tower feature, its score and
the success flag, and the server publishes a finished episode on vlc/<ns>/loop/episode/<actor>."""

import queue

import numpy as np
import pytest
import torch

from vlc_client import keys, reward_client
from vlc_client.proto import Reward
from vlc_client.render_spec import RenderSpec
from vlc_service.checkpoint_files import CheckpointConfig
from vlc_service.episodes import EpisodeDecodeError, decode_episode, encode_episode
from vlc_service.model import Critic, ModelConfig
from vlc_service.streaming import LoadedModel, Scored, StepInput, StreamingScorer

TOWER = ModelConfig(image_encoder="efficientnet-lite0", text_encoder="hashed", text_dim=16, width=32,
                    heads=2)  # fmt: skip
RENDER = {"camera": "corner", "width": 32, "height": 32}


def tower_model(version="vlc-tower0000000"):
    torch.manual_seed(0)
    return LoadedModel(Critic(TOWER), version, CheckpointConfig(model=TOWER, render=RenderSpec.from_dict(RENDER)))


def steps(video, episode="ep-0", succeed_from=None, actor="a0", caption="open the drawer"):
    return [
        StepInput(actor, episode, t, caption, frame, last=t == len(video) - 1,
                  success=succeed_from is not None and t >= succeed_from)
        for t, frame in enumerate(video)
    ]  # fmt: skip


def test_a_finished_episode_keeps_its_frozen_features_scores_and_first_success(kit):
    model = tower_model()
    scorer = StreamingScorer(model, keep_episodes=True)
    video = kit.frames(14, size=32, seed=3)
    outcomes = [scorer.process([item])[0] for item in steps(video, succeed_from=6)]
    assert all(isinstance(o, Scored) for o in outcomes)
    (episode,) = scorer.finished
    with torch.no_grad():
        expected = model.model.encode_frozen(torch.from_numpy(video)).to(torch.float16).numpy()  # (14, 1280)
    assert episode.frozen.dtype == np.float16 and episode.frozen.shape == expected.shape
    np.testing.assert_allclose(episode.frozen.astype(np.float32), expected.astype(np.float32), atol=2e-2)
    np.testing.assert_allclose(episode.scores, [o.score for o in outcomes], atol=1e-6)
    assert (episode.first_success_step, episode.success, episode.model_version) == (6, True, model.version)
    assert (
        episode.feature_spec["tower"]["name"] == "efficientnet-lite0"
        and episode.feature_spec["render"] == RenderSpec.from_dict(RENDER).to_dict()
    )
    back = decode_episode(encode_episode(episode, "s0"))
    np.testing.assert_array_equal(back.frozen, episode.frozen)
    np.testing.assert_array_equal(back.scores, episode.scores)
    assert (back.caption, back.first_success_step, back.feature_spec) == (episode.caption, 6, episode.feature_spec)


def test_only_complete_episodes_are_handed_over_and_nothing_is_kept_unless_asked(kit):
    video = kit.frames(5, size=32)
    scorer = StreamingScorer(tower_model(), keep_episodes=True)
    scorer.process(steps(video)[:-1])  # no last step yet
    assert not scorer.finished
    scorer.process(steps(video)[-1:])
    assert len(scorer.finished) == 1 and not scorer.finished[0].success
    plain = StreamingScorer(tower_model())
    plain.process(steps(video))
    assert not plain.finished and plain.episodes == {}


def test_bad_episode_bytes_are_refused_with_a_reason(kit):
    scorer = StreamingScorer(tower_model(), keep_episodes=True)
    scorer.process(steps(kit.frames(4, size=32)))
    good = encode_episode(scorer.finished[0])
    with pytest.raises(EpisodeDecodeError, match="undecodable"):
        decode_episode(b"\xff\xfe junk")
    with pytest.raises(EpisodeDecodeError, match="steps"):
        decode_episode(good, max_steps=3)
    from vlc_client.proto import EpisodeFeatures

    short = EpisodeFeatures()
    short.ParseFromString(good)
    short.features = short.features[:-2]
    with pytest.raises(EpisodeDecodeError, match="feature bytes"):
        decode_episode(short.SerializeToString())


def test_the_server_publishes_each_finished_episode_after_its_last_answer(sessions, serve, kit):
    model = tower_model()
    serve(model, publish_episodes=True)
    inbox: queue.Queue = queue.Queue()
    sub = sessions[1].declare_subscriber(keys.loop_episodes(kit.NS), lambda s: inbox.put(s.payload.to_bytes()))
    actor = kit.Actor(sessions[1], "arm-1")
    video = kit.frames(9, size=32, seed=1)
    for t, frame in enumerate(video):
        obs = reward_client.observation("arm-1", "ep-7", t, frame, kit.CAPTION, last=t == 8, success=t >= 5)
        actor.send_raw(obs.SerializeToString())
    answers = actor.answers(9)
    assert all(isinstance(a, Reward) for a in answers)
    episode = decode_episode(inbox.get(timeout=10))
    assert (episode.actor_id, episode.episode_id, episode.steps, episode.first_success_step) == ("arm-1", "ep-7", 9, 5)
    np.testing.assert_allclose(episode.scores, [a.score for a in answers], atol=1e-6)
    assert episode.model_version == model.version
    sub.undeclare()
    actor.close()


def test_publishing_episodes_needs_a_frozen_tower(sessions, kit):
    from vlc_service.server import CriticServer

    with pytest.raises(ValueError, match="frozen image tower"):
        CriticServer(sessions[0], kit.tiny_model(), namespace=kit.NS, publish_episodes=True, follow_models=False)
