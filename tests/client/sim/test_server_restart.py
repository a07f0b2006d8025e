"""A user's RL run through a server restart: Stable-Baselines3's SAC on `gymnasium.make("vlc/...")`
while the real vlc-server subprocess it talks to is killed (SIGKILL) and started again."""

import os
import subprocess
import time

import gymnasium as gym
import pytest
import torch

import vlc_client.sim  # noqa: F401  (registers the vlc/<task> ids)
from vlc_client import server_process


def start_server(path, endpoint, server_id, log):
    if not path.exists():
        from vlc_service import checkpoint
        from vlc_service.model import Critic, ModelConfig

        torch.manual_seed(0)
        checkpoint.save(
            path, Critic(ModelConfig.tiny()), extra={"render": {"camera": "corner", "width": 32, "height": 32}}
        )
    return server_process.start_server(
        ["--checkpoint", str(path), "--listen", endpoint, "--namespace", "test", "--server-id", server_id],
        stdout=log, stderr=subprocess.STDOUT, env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )  # fmt: skip


@pytest.mark.slow  # SB3's SAC for 400 steps, a server killed and restarted under it: about a minute here
def test_sb3_sac_runs_through_a_server_killed_and_restarted_and_completes(tmp_path, endpoint):
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import BaseCallback

    log = open(tmp_path / "servers.log", "w")
    servers = [start_server(tmp_path / "tiny", endpoint, "srv-1", log)]
    server_process.wait_for_server_at(endpoint, "test", servers[0], timeout=60)

    class KillAndRestart(BaseCallback):
        def __init__(self):
            super().__init__()
            self.killed_at = None

        def _on_step(self):
            if self.num_timesteps == 150:  # mid-episode, SAC already updating
                servers[0].kill()  # SIGKILL: no goodbye on the bus
                servers[0].wait()
                self.killed_at = time.monotonic()
                servers.append(start_server(tmp_path / "tiny", endpoint, "srv-2", log))
            return True

    env = gym.make("vlc/reach-v3", connect=endpoint, namespace="test", max_episode_steps=100)
    callback = KillAndRestart()
    try:
        model = SAC("MlpPolicy", env, learning_starts=50, batch_size=32, seed=0)
        model.learn(total_timesteps=400, callback=callback)
        done = time.monotonic()
        assert model.num_timesteps == 400
        losses, waited = env.get_wrapper_attr("server_losses"), env.get_wrapper_attr("server_wait_total_s")
        assert losses == 1  # the one episode in flight ended at the lost step
        assert 0 < waited < done - callback.killed_at
        print(f"server restart: {waited:.1f} s waited for the new server, one episode ended early")
    finally:
        env.close()
        for server in servers:
            server.kill()
            server.wait()
        log.close()
