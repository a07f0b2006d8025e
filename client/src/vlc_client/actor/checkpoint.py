"""A run's whole training state between episodes, so that a stopped run goes on where it was.

A 50 000-step SAC run takes about an hour on one core of this project's machines, longer than
what is left of a session after a start, so a run that restarted from scratch would never end.
Every --checkpoint-every steps, at the next episode's end, the actor writes
OUT/checkpoint.safetensors: the networks, their Adam moments, the replay buffer's filled rows and
torch's generator as tensors; the step, the run's settings, the random generators' and counters'
states as JSON in its header. `vlc-actor --resume` reads them back: the run then goes on as if it had never
stopped, transition for transition (tests/client/actor/test_checkpoint.py checks the weights at
the end against an uninterrupted run's).

Between episodes nothing is in flight: every pipelined reward of the episode has arrived, and the
next episode has not begun. Not kept: the closed loop's map of stored episodes (relabels of
episodes from before a resume are skipped and counted as unknown) and the profile's clocks (the
resumed part is timed on its own).
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
from typing import TYPE_CHECKING, Any

from vlc_client.atomic_files import replacing, write_text

if TYPE_CHECKING:  # torch loads with the run, not with vlc-actor --help
    import numpy as np
    import torch

FILE = "checkpoint.safetensors"
FORMAT = 1

# Settings that may differ between a run and its resumption: where it talks and how it is run,
# not what it learns.
FREE_SETTINGS = frozenset({"actor_id", "bus", "server_wait_s", "reward_timeout_s", "threads", "device", "rerun",
                           "out", "resume", "checkpoint_every"})  # fmt: skip


def settings_of(args: Any) -> dict[str, Any]:
    """A run's options as plain JSON values (as policy.json records them)."""
    return json.loads(json.dumps(dataclasses.asdict(args), default=str))


def generator_state(rng: np.random.Generator) -> dict[str, Any]:
    return rng.bit_generator.state  # plain ints and strings: JSON keeps them exactly


def restore_generator(rng: np.random.Generator, state: dict[str, Any]) -> None:
    rng.bit_generator.state = state


def optimizer_tensors(name: str, optimizer: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], dict]:
    """Adam's per-parameter moments as flat tensors, its parameter groups as JSON."""
    state = optimizer.state_dict()
    tensors = {
        f"{name}.{index}.{key}": value.detach().cpu().contiguous()
        for index, moments in state["state"].items()
        for key, value in moments.items()
    }
    return tensors, {
        "param_groups": state["param_groups"],
        "keys": sorted({k for m in state["state"].values() for k in m}),
    }


def load_optimizer(name: str, optimizer: torch.optim.Optimizer, tensors: dict[str, torch.Tensor], meta: dict) -> None:
    indices = sorted({int(key.split(".")[1]) for key in tensors if key.startswith(f"{name}.")})
    state = {i: {key: tensors[f"{name}.{i}.{key}"] for key in meta["keys"]} for i in indices}
    optimizer.load_state_dict({"state": state, "param_groups": meta["param_groups"]})


@dataclasses.dataclass
class Checkpoint:
    """What OUT/checkpoint.safetensors holds: the step it was taken after, the run's settings, the
    rest of its state as JSON (counters, generators, the summary so far) and its tensors. One file,
    the JSON in its header: it is replaced whole, so a stop while writing leaves the earlier one."""

    step: int
    settings: dict[str, Any]
    state: dict[str, Any]
    tensors: dict[str, torch.Tensor]

    @classmethod
    def read(cls, out: pathlib.Path) -> Checkpoint | None:
        """The checkpoint in run directory `out`, or None when there is none."""
        from safetensors import safe_open

        if not (out / FILE).exists():
            return None
        with safe_open(str(out / FILE), "pt") as file:
            header = file.metadata() or {}
            if header.get("format") != str(FORMAT):
                raise ValueError(f"{out / FILE} is checkpoint format {header.get('format')}, "
                                 f"this vlc-actor reads {FORMAT}")  # fmt: skip
            tensors = {name: file.get_tensor(name) for name in file.keys()}
        state = json.loads(header["state"])
        return cls(state.pop("step"), state.pop("settings"), state, tensors)

    def write(self, out: pathlib.Path) -> None:
        from safetensors.torch import save_file

        header = {
            "format": str(FORMAT),
            "state": json.dumps({**self.state, "step": self.step, "settings": self.settings}),
        }
        with replacing(out / FILE) as tmp:
            save_file(self.tensors, str(tmp), metadata=header)

    def check(self, settings: dict[str, Any], out: pathlib.Path, defaults: dict[str, Any] | None = None) -> None:
        """A clear error when the checkpoint is of a run with other settings. A setting vlc-actor
        gained after the checkpoint was written counts as its default there (`defaults`): the run
        was made with the behaviour that default keeps."""
        then = {**(defaults or {}), **self.settings}
        differ = sorted(k for k in settings.keys() | then.keys()
                        if k not in FREE_SETTINGS and settings.get(k) != then.get(k))  # fmt: skip
        if differ:
            shown = ", ".join(f"{k}: {then.get(k)!r} then, {settings.get(k)!r} now" for k in differ)
            raise ValueError(f"{out} holds a checkpoint of a run with other settings ({shown}); "
                             "resume with the same settings, or use another --out")  # fmt: skip


def remove(out: pathlib.Path) -> None:
    """The run finished: its checkpoint is no longer needed (the policy is saved beside it)."""
    (out / FILE).unlink(missing_ok=True)


def truncate_metrics(path: pathlib.Path, step: int) -> int:
    """Drop the metrics a stopped run wrote after its checkpoint (the resumed run writes them
    again); returns how many lines were dropped."""
    if not path.exists():
        return 0
    lines = path.read_text().splitlines()
    kept = [line for line in lines if line.strip() and json.loads(line)["step"] <= step]
    write_text(path, "".join(line + "\n" for line in kept))
    return len(lines) - len(kept)
