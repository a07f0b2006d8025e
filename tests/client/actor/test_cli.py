"""vlc-actor as real subprocesses: sparse on its own, vlc against a real vlc-server, faults."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest
import torch

from vlc_client import server_process
from vlc_client.actor.cli import Args, main
from vlc_service import checkpoint
from vlc_service.model import Critic, ModelConfig

ACTOR = [sys.executable, "-m", "vlc_client.actor.cli"]
TINY_RUN = ["--task", "reach-v3", "--total-steps", "200", "--learning-starts", "100", "--max-episode-steps", "50",
            "--eval-every", "0", "--eval-episodes", "1", "--sac.batch-size", "32", "--sac.hidden", "32", "32"]  # fmt: skip


@pytest.mark.slow
def test_main_sparse_with_tiny_settings_trains_evaluates_and_saves(tmp_path):
    args = Args(task="reach-v3", reward="sparse", total_steps=150, learning_starts=50, max_episode_steps=50,
                eval_every=100, eval_episodes=1, out=tmp_path / "run", rerun=f"save:{tmp_path / 'a.rrd'}",
                actor_id="arm-7", namespace="lab")  # fmt: skip
    summary = main(args)
    assert summary["steps"] == 150 and summary["episodes"] == 3
    assert [e["step"] for e in summary["evals"]] == [100, 150]
    lines = [json.loads(x) for x in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert sum("return" in x for x in lines) == 3 and sum("eval_success_rate" in x for x in lines) == 2
    from safetensors.torch import load_file

    tensors = load_file(str(tmp_path / "run" / "policy.safetensors"))
    assert "actor.mean.weight" in tensors and "q.weights.0" in tensors
    from rerun.chunk import RrdReader

    rows = {}
    for chunk in RrdReader(tmp_path / "a.rrd").stream():
        rows[str(chunk.entity_path)] = rows.get(str(chunk.entity_path), 0) + chunk.num_rows
    assert rows["/vlc/lab/actor/arm-7/return"] == 3 and rows["/vlc/lab/actor/arm-7/eval_success_rate"] == 2


def start_server(tmp_path, endpoint, server_id="srv"):
    path = tmp_path / "tiny"
    if not path.exists():
        torch.manual_seed(0)
        render = {"camera": "corner", "width": 32, "height": 32}
        checkpoint.save(path, Critic(ModelConfig.tiny()), extra={"render": render})
    return server_process.start_server(
        ["--checkpoint", str(path), "--listen", endpoint, "--namespace", "test", "--server-id", server_id],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )  # fmt: skip


@pytest.fixture
def server(tmp_path, endpoint):
    process = start_server(tmp_path, endpoint)
    yield process
    process.kill()
    process.wait()


def wait_for_episodes(metrics, n, process, timeout=90):
    deadline = time.monotonic() + timeout
    while not (metrics.exists() and metrics.read_text().count("return") >= n):
        assert time.monotonic() < deadline and process.poll() is None, process.stderr.read() if process.poll() else ""
        time.sleep(0.2)


@pytest.mark.slow
@pytest.mark.parametrize(
    "pipeline,camera", [("0", "--camera-thread"), ("4", "--camera-thread"), ("4", "--no-camera-thread")]
)
def test_a_real_actor_gets_every_reward_from_a_real_server(tmp_path, endpoint, server, pipeline, camera):
    run = subprocess.run(
        ACTOR + TINY_RUN + ["--reward", "vlc", "--connect", endpoint, "--namespace", "test", "--out", str(tmp_path / "a"),
                            "--pipeline", pipeline, camera],
        capture_output=True, text=True, timeout=240,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr
    server.send_signal(signal.SIGTERM)
    out, _ = server.communicate(timeout=30)
    # 200 steps + 4 resets (step 0 of each episode: the first, and one after each of the 3 that
    # ended at steps 50, 100, 150; none after the run's last step), every one answered with a reward.
    assert "204 observations, 204 rewards, 0 errors" in out
    profile = json.loads((tmp_path / "a" / "policy.json").read_text())["profile"]
    assert profile["steps"] == 200 and profile["ms_per_step"]["update"] > 0 and profile["server_ms_per_answer"] > 0
    # The parts add up to the loop's wall time ("other" being the rest, never negative).
    assert sum(profile["ms_per_step"].values()) * 200 / 1e3 == pytest.approx(profile["wall_s"], rel=0.01)
    assert profile["ms_per_step"]["other"] >= 0
    if camera == "--camera-thread":
        assert profile["camera_thread"]["frames"] == 204 and "camera_wait" in profile["critic_step_ms_per_step"]
    else:
        assert "camera_thread" not in profile and profile["critic_step_ms_per_step"]["render"] > 0


@pytest.mark.slow
def test_no_server_is_a_clear_exit_not_a_hang(tmp_path, endpoint):
    # Not a hang: the actor exits by itself after its 2 s wait (the subprocess timeout is only the
    # guard; no wall-clock bound here, the machine is shared and its import time varies).
    run = subprocess.run(
        ACTOR + TINY_RUN + ["--reward", "vlc", "--connect", endpoint, "--server-wait-s", "2", "--out", str(tmp_path / "a")],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert run.returncode == 2 and "vlc-actor: error: no vlc-server on namespace 'default'" in run.stderr
    assert "within 2 s" in run.stderr


@pytest.mark.slow
def test_the_server_killed_mid_run_stops_the_actor_within_seconds(tmp_path, endpoint, server):
    actor = subprocess.Popen(
        ACTOR + TINY_RUN[:2] + ["--total-steps", "100000", "--max-episode-steps", "50", "--reward", "vlc",
                                "--connect", endpoint, "--namespace", "test", "--out", str(tmp_path / "a")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        wait_for_episodes(tmp_path / "a" / "metrics.jsonl", 1, actor)  # an episode went by
        server.kill()
        killed = time.monotonic()
        _, err = actor.communicate(timeout=30)
    finally:
        actor.kill()
    assert actor.returncode == 2 and "went away" in err
    assert time.monotonic() - killed < 15
    assert (tmp_path / "a" / "policy.safetensors").exists()  # nothing lost


@pytest.mark.slow
def test_sigterm_stops_the_actor_like_ctrl_c_and_saves_its_policy(tmp_path):
    actor = subprocess.Popen(
        ACTOR + TINY_RUN[:2] + ["--total-steps", "100000", "--max-episode-steps", "50", "--reward", "sparse",
                                "--out", str(tmp_path / "a")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        wait_for_episodes(tmp_path / "a" / "metrics.jsonl", 1, actor)
        actor.send_signal(signal.SIGTERM)  # how make demo, vlc-bench rl, docker stop end it
        _, err = actor.communicate(timeout=30)
    finally:
        actor.kill()
    assert actor.returncode == 130 and "interrupted (policy saved)" in err
    assert (tmp_path / "a" / "policy.safetensors").exists()
    assert json.loads((tmp_path / "a" / "policy.json").read_text())["steps"] >= 50


def test_a_transition_is_never_trained_on_before_its_reward_is_in():
    import numpy as np

    from vlc_client.actor.sac import ReplayBuffer

    buffer = ReplayBuffer(obs_dim=1, act_dim=1, size=100)
    waiting = [buffer.add([i], [0], 0.0, [i], False, ready=i % 3 != 0) for i in range(30)]
    drawn = buffer.sample(5000)["obs"].numpy().ravel()
    assert not np.isin(drawn, [i for i in range(30) if i % 3 == 0]).any()
    buffer.fill(waiting[0], 7.0)
    assert 0 in buffer.sample(5000)["obs"].numpy().ravel() and buffer.rew[waiting[0]] == 7.0


def vlc_actor(endpoint, out, *extra):
    """A tiny vlc-mode actor subprocess (later flags override TINY_RUN's)."""
    argv = ACTOR + TINY_RUN + ["--reward", "vlc", "--connect", endpoint, "--namespace", "test", "--out", str(out)]
    return subprocess.Popen([*argv, *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.slow
def test_on_server_loss_sparse_goes_on_and_counts_the_sparse_steps(tmp_path, endpoint, server):
    actor = vlc_actor(endpoint, tmp_path / "a", "--total-steps", "600", "--on-server-loss", "sparse")
    try:
        wait_for_episodes(tmp_path / "a" / "metrics.jsonl", 1, actor)
        server.kill()
        out, err = actor.communicate(timeout=120)
    finally:
        actor.kill()
    assert actor.returncode == 0, err
    assert "continuing on sparse reward" in out and "steps on sparse reward meanwhile" in out
    summary = json.loads((tmp_path / "a" / "policy.json").read_text())
    assert summary["steps"] == 600 and summary["critic_losses"] >= 1 and summary["sparse_fallback_steps"] > 0


def restart_gap(endpoint, replacement, timeout=60.0) -> float:
    """Seconds from the replacement server's liveliness token to its first observation."""
    from vlc_client.bus import BusConfig, open_session

    session = open_session(BusConfig(connect=(endpoint,)))
    try:
        server_process.wait_for_server(session, "test", replacement, server_id="srv-2", timeout=timeout, poll_s=0.01)
        up = time.monotonic()
        while (status := server_process.query_status(session, "test", timeout=2.0)) is None or not status.observations:
            assert time.monotonic() - up < timeout, "the actor never came back"
            time.sleep(0.05)
        return time.monotonic() - up
    finally:
        session.close()


@pytest.mark.slow
def test_on_server_loss_wait_resumes_when_a_server_comes_back(tmp_path, endpoint, server):
    actor = vlc_actor(endpoint, tmp_path / "a", "--total-steps", "300", "--on-server-loss", "wait")
    replacement = None
    try:
        wait_for_episodes(tmp_path / "a" / "metrics.jsonl", 1, actor)
        server.kill()  # SIGKILL, mid-episode
        time.sleep(3)
        assert actor.poll() is None  # waiting, not gone
        replacement = start_server(tmp_path, endpoint, "srv-2")
        gap = restart_gap(endpoint, replacement)
        print(f"restart gap: the actor's first observation {gap:.2f} s after the new server's token")
        assert gap < 5.0
        out, err = actor.communicate(timeout=180)
    finally:
        actor.kill()
        if replacement is not None:
            replacement.kill()
    assert actor.returncode == 0, err
    assert "waiting for a server" in out and "a server is back" in out
    summary = json.loads((tmp_path / "a" / "policy.json").read_text())
    assert summary["steps"] == 300 and summary["critic_losses"] >= 1 and summary["sparse_fallback_steps"] == 0


@pytest.mark.slow
def test_a_router_restarted_behind_client_mode_processes_has_the_actor_stepping_within_seconds(tmp_path, endpoint):
    """kill -9 the router between a client-mode server and actor; both reconnect to its replacement."""
    from vlc_client.bus import BusConfig, open_session

    def router():
        process = subprocess.Popen([sys.executable, "-m", "vlc_service.router", "--listen", endpoint],
                                   stdout=subprocess.PIPE, text=True)  # fmt: skip
        assert "vlc-router: routing on" in process.stdout.readline()
        return process

    start_server(tmp_path, endpoint).kill()  # writes the tiny checkpoint
    processes = [router()]
    processes.append(server_process.start_server(
        ["--checkpoint", str(tmp_path / "tiny"), "--mode", "client", "--connect", endpoint, "--namespace", "test",
         "--server-id", "behind"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    ))  # fmt: skip
    actor = vlc_actor(endpoint, tmp_path / "a", "--total-steps", "400", "--mode", "client", "--on-server-loss",
                      "wait", "--server-wait-s", "60")  # fmt: skip
    processes.append(actor)
    session = None
    try:
        wait_for_episodes(tmp_path / "a" / "metrics.jsonl", 1, actor)
        processes[0].kill()
        processes[0].wait()
        time.sleep(2)
        processes[0] = router()
        restarted = time.monotonic()
        session = open_session(BusConfig(mode="client", connect=(endpoint,)))
        before = None
        while True:
            assert time.monotonic() - restarted < 30, "the actor never stepped again"
            status = server_process.query_status(session, "test", timeout=1.0)
            if status is not None and before is None:
                before = status.observations
            elif status is not None and status.observations > before:
                break
            time.sleep(0.05)
        gap = time.monotonic() - restarted
        print(f"router restart gap: the actor's next observation {gap:.2f} s after the new router")
        assert gap < 5.0
        out, err = actor.communicate(timeout=180)
        assert actor.returncode == 0, err
    finally:
        if session is not None:
            session.close()
        for process in reversed(processes):
            process.kill()
            process.wait()


def test_vlc_runs_pipeline_four_rewards_by_default_and_other_rewards_ignore_it():
    assert Args().pipeline == 4 and Args().camera_thread
    assert Args(reward="sparse", learning_starts=2).pipeline == 4  # nothing in flight without a critic
    with pytest.raises(ValueError, match="--pipeline must be in"):
        Args(reward="vlc", learning_starts=3)
    assert Args(reward="vlc", learning_starts=3, pipeline=0).pipeline == 0
