"""The VLC-rewarded env: reward arithmetic on known numbers, and a real Meta-World episode."""

import threading
import time

import gymnasium as gym
import numpy as np
import pytest

from vlc_client.camera_thread import CameraThread
from vlc_client.reward_client import RewardClient
from vlc_client.reward_env import ReturnScaler, VLCRewardEnv, metaworld_camera


class Scripted(gym.Env):
    """Hands out a fixed sequence of rewards, terminating where told."""

    observation_space = gym.spaces.Box(-1, 1, (1,))
    action_space = gym.spaces.Box(-1, 1, (1,))

    def __init__(self, rewards, terminal_at):
        self.rewards, self.terminal_at, self.i = rewards, set(terminal_at), 0

    def reset(self, **kwargs):
        return np.zeros(1, np.float32), {}

    def step(self, action):
        r, self.i = self.rewards[self.i], self.i + 1
        return np.zeros(1, np.float32), r, self.i - 1 in self.terminal_at, False, {}


def test_scaling_matches_gymnasiums_normalize_reward():
    rewards = np.random.default_rng(0).normal(0.3, 2.0, 300).tolist()
    ends = {49, 120, 250}
    reference = gym.wrappers.NormalizeReward(Scripted(rewards, ends), gamma=0.99)
    reference.reset()
    expected = [reference.step(np.zeros(1))[1] for _ in rewards]
    scaler = ReturnScaler(gamma=0.99)
    np.testing.assert_allclose([scaler(r, i in ends) for i, r in enumerate(rewards)], expected, rtol=1e-9)


def test_reward_is_weighted_sum_of_scaled_vlc_and_sparse_success():
    env = VLCRewardEnv.__new__(VLCRewardEnv)  # the arithmetic alone, no bus
    env.w_vlc, env.w_sparse, env.scaler, env.after_success = 1.0, 50.0, None, "score"
    reward, info = env.combine(0.25, 3.0, success=True, terminated=False, env_reward=7.0, info={"success": 1.0})
    assert reward == pytest.approx(0.25 + 50.0)
    assert info["vlc_raw_reward"] == 0.25 and info["sparse_reward"] == 1.0 and info["env_reward"] == 7.0
    env.scaler = ReturnScaler(gamma=0.5)
    # One step: the discounted return is 2.0, merged into the prior (mean 0, var 1, count 1e-4).
    reward, info = env.combine(2.0, 0.0, success=False, terminated=False, env_reward=0.0, info={})
    count = 1e-4 + 1
    var = (1.0 * 1e-4 + 4.0 * 1e-4 / count) / count
    assert reward == pytest.approx(2.0 / np.sqrt(var + 1e-8)) and info["vlc_reward"] == reward


def test_a_real_metaworld_episode_gets_its_rewards_from_a_real_server(sessions, serve, kit):
    from vlc_client.sim.env import make_env
    from vlc_client.sim.render import RenderSpec

    serve(kit.tiny_model())
    raw = make_env("reach-v3")  # no scene set by hand: the env's own scene sequence
    raw.unwrapped.max_path_length = 20
    camera = metaworld_camera(raw, RenderSpec(camera="corner", width=32, height=32))
    with RewardClient(sessions[1], "arm-0", kit.NS) as client:
        env = VLCRewardEnv(raw, client, "reach the goal", render=camera, normalize=False)
        obs, info = env.reset(seed=0)
        assert info["vlc_score"] is not None and info["vlc_episode"].endswith("-0")
        rewards = []
        for _ in range(10):
            obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
            rewards.append(info["vlc_raw_reward"])
            assert reward == pytest.approx(info["vlc_raw_reward"] + 50.0 * info["sparse_reward"])
        assert len(set(rewards)) > 1 and info["model_version"] == "vlc-tiny000000"
    camera.close()


@pytest.mark.slow  # a real server, a swap and two Meta-World episodes: about 10 s here
def test_a_model_swapped_in_mid_episode_serves_the_next_episode_and_the_reward_scale_runs_on(sessions, serve, kit):
    """The closed loop's swaps, as an actor sees them (docs/loop.md): the running episode keeps its
    model; the next one gets the new model; the return scaler's statistics are not reset."""
    from vlc_client.sim.env import make_env
    from vlc_client.sim.render import RenderSpec

    server = serve(kit.tiny_model())
    raw = make_env("reach-v3")
    raw.unwrapped.max_path_length = 20
    camera = metaworld_camera(raw, RenderSpec(camera="corner", width=32, height=32))
    with RewardClient(sessions[1], "arm-0", kit.NS) as client:
        env = VLCRewardEnv(raw, client, "reach the goal", render=camera)
        env.reset(seed=0)
        versions = []
        for t in range(6):
            versions.append(env.step(env.action_space.sample())[-1]["model_version"])
            if t == 2:
                server._swap_in(kit.tiny_model(seed=1, version="vlc-tiny111111"))
        seen = env.scaler.returns.count
        env.reset(seed=1)
        versions += [env.step(env.action_space.sample())[-1]["model_version"] for _ in range(3)]
    camera.close()
    assert versions == ["vlc-tiny000000"] * 6 + ["vlc-tiny111111"] * 3
    assert env.scaler.returns.count == pytest.approx(seen + 3) and seen > 6  # one running scale over both models


def test_pipelined_and_blocking_modes_give_the_same_rewards_for_the_same_frames(sessions, serve, kit):
    serve(kit.tiny_model())
    frames = list(kit.frames(40, seed=4))

    def run(pipelined, threaded=False):
        feed = iter(frames)
        camera = CameraThread(lambda: lambda: next(feed)) if threaded else (lambda: next(feed))
        env = VLCRewardEnv(Scripted([0.0] * 40, terminal_at=[]), client, kit.CAPTION, render=camera)
        env.reset()
        if not pipelined:
            return [env.step(np.zeros(1))[1] for _ in range(15)]
        pending = [env.step_pipelined(np.zeros(1))[1] for _ in range(15)]  # all in flight at once
        rewards = [env.resolve(p)[0] for p in pending]
        env.close()
        return rewards

    with RewardClient(sessions[1], "arm-0", kit.NS) as client:
        blocking, pipelined, threaded = run(False), run(True), run(True, threaded=True)
    assert pipelined == pytest.approx(blocking, abs=1e-6)  # same scores, same scaling, same order
    assert threaded == pytest.approx(blocking, abs=1e-6)  # and rendered on the camera's thread


class Succeeding(Scripted):
    """Scripted, its task done from step `at` (1-based) on, and undone again from step `lost`."""

    def __init__(self, steps, at, lost=None):
        super().__init__([0.0] * steps, terminal_at=[])
        self.at, self.lost = at, lost or steps + 1

    def step(self, action):
        obs, reward, terminated, truncated, _ = super().step(action)
        return obs, reward, terminated, truncated, {"success": float(self.at <= self.i < self.lost)}


def test_after_success_hold_keeps_the_critics_term_at_its_first_success(sessions, serve, kit):
    serve(kit.tiny_model())
    frames = list(kit.frames(60, seed=5))

    def run(after_success, pipelined=False):
        feed = iter(frames)
        env = VLCRewardEnv(Succeeding(20, at=8, lost=14), client, kit.CAPTION, render=lambda: next(feed),
                           normalize=False, after_success=after_success)  # fmt: skip
        env.reset()
        if pipelined:
            pending = [env.step_pipelined(np.zeros(1))[1] for _ in range(20)]
            infos = [env.resolve(p)[1] for p in pending]
        else:
            infos = [env.step(np.zeros(1))[-1] for _ in range(20)]
        scores = np.array([0.0] + [i["vlc_score"] for i in infos])  # (21,): step 0's is put right below
        return infos, scores, env

    with RewardClient(sessions[1], "arm-0", kit.NS) as client:
        score, _, _ = run("score")
        held, scores, env = run("hold")
        piped, _, _ = run("hold", pipelined=True)
    raw = [i["vlc_raw_reward"] for i in score]
    kept = [i["vlc_raw_reward"] for i in held]
    assert kept[:8] == pytest.approx(raw[:8], abs=1e-6)  # steps 1-7: no success yet, the critic's own
    assert kept[7:] == pytest.approx([raw[7]] * 13, abs=1e-6)  # from step 8 on: held, even after the success is lost
    assert len(set(np.round(raw[7:], 6))) > 1  # the critic's own score moved on
    served = [i["vlc_score"] for i in score]
    assert [i["vlc_score"] for i in held] == pytest.approx(served, abs=1e-6)  # the scores are the critic's, as served
    assert [i["vlc_raw_reward"] for i in piped] == pytest.approx(kept, abs=1e-6)
    # A relabel's arithmetic holds the same way (scores (T + 1,): step 0's score is raw's offset).
    scores[0] = held[0]["vlc_score"] - kept[0]
    success = np.array([i["sparse_reward"] for i in held])
    rewards = env.rewards_for(scores, success)  # (20,)
    np.testing.assert_allclose(rewards, np.asarray(kept) + 50.0 * success, atol=1e-5)
    with pytest.raises(ValueError, match="after_success"):
        VLCRewardEnv(Succeeding(2, at=1), client, kit.CAPTION, render=lambda: frames[0], after_success="max")


class CountingEnv(Scripted):
    """Scripted, noting whether a step ever came while the camera was rendering."""

    def __init__(self, rendering: threading.Event):
        super().__init__([0.0] * 10, terminal_at=[])
        self.rendering, self.stepped_while_rendering = rendering, False

    def step(self, action):
        self.stepped_while_rendering |= self.rendering.is_set()
        return super().step(action)


def test_with_a_camera_thread_a_pipelined_step_returns_before_its_frame_and_the_next_step_waits_for_it(
    sessions, serve, kit
):
    serve(kit.tiny_model())
    frame = next(iter(kit.frames(1, seed=1)))
    rendering, release = threading.Event(), threading.Event()

    def gated_camera():  # holds each frame until the test lets it go
        rendering.set()
        release.wait(10)
        rendering.clear()
        release.clear()
        return frame

    with RewardClient(sessions[1], "arm-0", kit.NS) as client:
        camera = CameraThread(lambda: gated_camera)
        inner = CountingEnv(rendering)
        env = VLCRewardEnv(inner, client, kit.CAPTION, render=camera, normalize=False)
        release.set()
        env.reset()  # step 0 is blocking: rendered and answered before reset returns
        _, pending, *_ = env.step_pipelined(np.zeros(1))
        assert rendering.wait(5) and not pending.done()  # the caller has its step back; the frame is not done
        second = threading.Thread(target=env.step_pipelined, args=(np.zeros(1),))
        second.start()
        second.join(0.3)
        assert second.is_alive() and not inner.stepped_while_rendering  # the next step waits for the camera
        release.set()
        second.join(10)
        release.set()
        assert np.isfinite(env.resolve(pending)[0]) and not inner.stepped_while_rendering
        env.close()


def _reach_env(client, **options):
    from vlc_client.sim.env import make_env
    from vlc_client.sim.render import RenderSpec

    raw = make_env("reach-v3")
    camera = metaworld_camera(raw, RenderSpec(camera="corner", width=32, height=32))
    return VLCRewardEnv(raw, client, "reach the goal", render=camera, normalize=False, closing=(camera,), **options)


def test_a_server_gone_mid_episode_ends_it_and_the_next_reset_waits_for_a_new_server(sessions, serve, kit):
    import logging

    from vlc_client.reward_client import NoServerError

    servers = [serve(kit.tiny_model())]
    waiting = threading.Event()  # set when the env says it waits for a server

    class Watch(logging.Handler):
        def emit(self, record):
            if "waiting up to" in record.getMessage():
                waiting.set()

    def restart():  # a new server half a second into the wait
        waiting.wait(30)
        time.sleep(0.5)
        servers.append(serve(kit.tiny_model()))

    logging.getLogger("vlc.env").addHandler(watch := Watch())
    with RewardClient(sessions[1], "arm-0", kit.NS) as client:
        env = _reach_env(client)  # on_server_loss="wait" by default
        env.reset(seed=0)
        for _ in range(3):
            _, _, _, truncated, info = env.step(env.action_space.sample())
            assert not truncated
        held, lost_episode = info["vlc_raw_reward"], env.episode_id
        servers[0].close()
        while client.servers():
            time.sleep(0.01)
        _, reward, _, truncated, info = env.step(env.action_space.sample())
        assert truncated and info["vlc_server_lost"] and env.server_losses == 1
        assert info["vlc_raw_reward"] == held and reward == pytest.approx(held + 50.0 * info["sparse_reward"])
        threading.Thread(target=restart, daemon=True).start()
        _, info = env.reset(seed=1)  # waits for the new server
        assert waiting.is_set() and env.server_wait_total_s >= 0.4 and info["vlc_episode"] != lost_episode
        assert info["vlc_score"] is not None  # its own step 0: the next rewards are offset by it
        _, _, _, truncated, info = env.step(env.action_space.sample())
        assert not truncated and info["model_version"] == "vlc-tiny000000"
        env.close()

        servers[1].close()  # no server again: "wait" gives up after server_wait_s, "raise" at once
        while client.servers():
            time.sleep(0.01)
        with pytest.raises(NoServerError, match="no vlc-server came back.*within 0.3 s"):
            _reach_env(client, server_wait_s=0.3).reset(seed=0)
        with pytest.raises(NoServerError, match="liveliness token is gone"):
            _reach_env(client, on_server_loss="raise").reset(seed=0)
    logging.getLogger("vlc.env").removeHandler(watch)
