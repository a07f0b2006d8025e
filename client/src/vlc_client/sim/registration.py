"""Gymnasium ids for the VLC-rewarded Meta-World envs: `gymnasium.make("vlc/drawer-open-v3")`.

Importing `vlc_client.sim` registers one id per MW50 task. The env it makes is `make_env(task)`
(a scene sequence, an observation space Gymnasium accepts) inside `VLCRewardEnv`, rendered the
way the running critic was trained (the render spec in its status), captioned with the task's
own caption unless given one, its reward unscaled (`NormalizeVLCReward` adds the paper's
scaling). With no `client`, it opens its own session and RewardClient to
`connect` and closes them with the env.
"""

from __future__ import annotations

import uuid

import gymnasium as gym

from vlc_client.keys import DEFAULT_ENDPOINT, DEFAULT_NAMESPACE
from vlc_client.tasks import MW50, caption_of

NAMESPACE = "vlc"
ENTRY_POINT = "vlc_client.sim.registration:make_vlc_env"


def register_envs() -> None:
    """Register `vlc/<task>` for every MW50 task (again is a no-op)."""
    for task in MW50:
        env_id = f"{NAMESPACE}/{task}"
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=ENTRY_POINT, kwargs={"task": task})


def make_vlc_env(
    task: str,
    *,
    client=None,
    connect: str = DEFAULT_ENDPOINT,
    namespace: str = DEFAULT_NAMESPACE,
    caption: str | None = None,
    seed: int = 0,
    actor_id: str | None = None,
    render_spec=None,
    normalize: bool = False,
    **reward_options,
):
    """`VLCRewardEnv(make_env(task, seed), ...)`; `reward_options` go to VLCRewardEnv (w_vlc, w_sparse, ...).

    Unscaled by default (reward = w_vlc * (score_t - score_0) + w_sparse * success), so the env is
    a function of its seed and actions and passes Gymnasium's `check_env`; wrap it in
    `vlc_client.reward_env.NormalizeVLCReward` for the paper's scaling (or pass normalize=True)."""
    from vlc_client.render_spec import RenderSpec
    from vlc_client.reward_env import VLCRewardEnv, metaworld_camera
    from vlc_client.sim.env import make_env

    caption = caption or caption_of(task)
    owned: list = []
    if client is None:
        from vlc_client.bus import BusConfig, open_session
        from vlc_client.reward_client import RewardClient

        session = open_session(BusConfig(connect=(connect,)))
        owned.append(session)
        try:
            client = RewardClient(session, actor_id or f"gym-{uuid.uuid4().hex[:8]}", namespace)
        except BaseException:
            session.close()
            raise
        owned.insert(0, client)  # closed before its session
    spec = render_spec or RenderSpec.served_in(client.status()) or RenderSpec()
    env = make_env(task, seed)
    camera = metaworld_camera(env, spec)
    return VLCRewardEnv(env, client, caption, render=camera, normalize=normalize, closing=(camera, *owned),
                        **reward_options)  # fmt: skip
