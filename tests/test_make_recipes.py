"""The make targets that rebuild the shipped critics call each command with options it accepts:
`make -n` prints the target's commands (nothing runs), and each is parsed by its own options."""

import pathlib
import shlex
import subprocess

import pytest
import tyro

ROOT = pathlib.Path(__file__).resolve().parents[1]


def commands_of(target: str, data: pathlib.Path) -> list[list[str]]:
    """The target's commands, its datasets moved under `data` and the hardening started from the
    shipped vlc-mw50 (options check that a dataset or a checkpoint exists)."""
    for name in ("loop", "gate", "eval"):
        (data / name).mkdir(exist_ok=True)
    where = [f"{var}_DATA={data / var.lower()}" for var in ("LOOP", "GATE", "EVAL")]
    where.append(f"HARDEN_START={ROOT / 'models' / 'vlc-mw50'}")
    dry = subprocess.run(["make", "-n", "--no-print-directory", target, *where], cwd=ROOT, capture_output=True,
                         text=True, timeout=60)  # fmt: skip
    assert dry.returncode == 0, dry.stderr
    lines = dry.stdout.replace("\\\n", " ").splitlines()  # a recipe's continued lines as one
    commands = (part.strip() for line in lines for part in line.replace("||", "&&").split("&&"))
    return [shlex.split(command) for command in commands if command.startswith(".venv/bin/")]


@pytest.mark.parametrize("target", ["model", "model-hardened"])
def test_each_vlc_command_of_the_target_parses(target, tmp_path):
    from vlc_trainer.datagen.cli import Args as DatagenArgs
    from vlc_trainer.eval_cli import Args as EvalArgs
    from vlc_trainer.harden_cli import Args as HardenArgs

    options = {"vlc-datagen": DatagenArgs, "vlc-eval": EvalArgs, "vlc-harden": HardenArgs}
    parsed = set()
    for argv in commands_of(target, tmp_path):  # a later repeat of an option wins, as on the command line
        name = pathlib.Path(argv[0]).name
        if name in options:
            tyro.cli(options[name], args=argv[1:])  # exits 2 on an option the command lacks
            parsed.add(name)
    assert parsed == ({"vlc-datagen", "vlc-eval", "vlc-harden"} if target == "model-hardened"
                      else {"vlc-datagen", "vlc-eval"})  # fmt: skip


def test_model_hardened_gates_the_deep_retraining_of_its_rounds_with_their_last_round_to_fall_back_on(tmp_path):
    from vlc_trainer.harden_cli import Args as HardenArgs

    argvs = commands_of("model-hardened", tmp_path)
    rounds, retrain = (tyro.cli(HardenArgs, args=a[1:]) for a in argvs if a[0].endswith("vlc-harden"))
    assert (rounds.round.tune, rounds.retrain_steps, rounds.round.caption_gate_margin) == ("captions", 0, 0.1)
    # the same rounds, then only the retraining: deep, ungated per caption (the script gates it with a fallback)
    assert (retrain.out, retrain.rounds, retrain.checkpoint) == (rounds.out, rounds.rounds, rounds.checkpoint)
    assert (retrain.round.tune, retrain.round.caption_gate_margin) == ("captions-deep", None) and retrain.retrain_steps
    gate = next(a for a in argvs if any(part.endswith("scripts/caption_gate.py") for part in a))
    assert gate[2] == f"{rounds.out}/retrained"
    assert gate[gate.index("--fallback") + 1] == f"{rounds.out}/published/round-{rounds.rounds:04d}"
    assert gate[gate.index("--start") + 1] == str(rounds.checkpoint)
