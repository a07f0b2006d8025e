"""The Meta-World env a vlc-actor trains and evaluates on."""

from __future__ import annotations

# A run seeded `seed` is evaluated on the scenes of run seed `seed + 10 000`: a block that no
# training run of a few thousand seeds, and no vlc-datagen default (seeds 0 and 1), ever draws.
EVALUATION_SEED_OFFSET = 10_000


def evaluation_seed(seed: int) -> int:
    """The run seed of the scenes a run seeded `seed` is evaluated on."""
    return seed + EVALUATION_SEED_OFFSET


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
