"""The Meta-World env a vlc-actor trains and evaluates on."""

from __future__ import annotations


class TaskEnv:
    """One Meta-World task; each reset draws one of its 50 scenes."""

    def __init__(self, task: str, seed: int, max_steps: int) -> None:
        from vlc_client.sim.env import Scene, SceneBank, bare_env

        self._scene, self._bank = Scene, SceneBank()
        self.task, self.seed = task, seed
        self.env = bare_env(task)
        self.env.max_path_length = max_steps

    def set_scene(self, number: int) -> None:
        self.env.set_task(self._bank.task(self._scene.numbered(self.task, self.seed, number)))
