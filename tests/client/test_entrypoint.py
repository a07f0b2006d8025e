"""vlc_client.entrypoint: every command parses, runs, and reports a bad input or an interrupt alike."""

import dataclasses
import sys

import pytest

from vlc_client import entrypoint


@dataclasses.dataclass(frozen=True)
class Args:
    count: int = 1
    """How many."""


@dataclasses.dataclass(frozen=True)
class Other:
    name: str = "x"


def run_with(argv, main, monkeypatch, **options):
    monkeypatch.setattr(sys, "argv", ["vlc-test", *argv])
    entrypoint.run("vlc-test", options.pop("args_type", Args), main, "A test command.", **options)


def test_the_parsed_config_reaches_main(monkeypatch):
    got = []
    run_with(["--count", "3"], got.append, monkeypatch)
    assert got == [Args(3)]


def test_subcommands_give_main_the_chosen_config(monkeypatch):
    got = []
    run_with(["other", "--name", "y"], got.append, monkeypatch, args_type={"args": Args, "other": Other})
    assert got == [Other("y")]


def test_an_expected_error_is_one_line_and_exit_2(monkeypatch, capsys):
    def main(args):
        raise ValueError("--count must be even")

    with pytest.raises(SystemExit) as stopped:
        run_with([], main, monkeypatch)
    assert stopped.value.code == 2
    assert capsys.readouterr().err == "vlc-test: error: --count must be even\n"


def test_an_unexpected_error_keeps_its_traceback(monkeypatch):
    def main(args):
        raise KeyError("a bug")

    with pytest.raises(KeyError):
        run_with([], main, monkeypatch)


def test_an_interrupt_says_what_was_kept_and_exits_130(monkeypatch, capsys):
    def main(args):
        raise KeyboardInterrupt

    with pytest.raises(SystemExit) as stopped:
        run_with([], main, monkeypatch, interrupted="interrupted; rerun to resume")
    assert stopped.value.code == 130 and capsys.readouterr().err == "vlc-test: interrupted; rerun to resume\n"


def test_a_bad_argument_is_refused_before_main_runs(monkeypatch):
    with pytest.raises(SystemExit) as stopped:
        run_with(["--count", "many"], lambda args: pytest.fail("main ran"), monkeypatch)
    assert stopped.value.code == 2


@dataclasses.dataclass(frozen=True)
class Inner:
    hidden: tuple[int, ...] = (400, 400)
    fused: bool = True


@dataclasses.dataclass(frozen=True)
class Outer:
    steps: int = 10
    name: str = "a"
    inner: Inner = Inner()
    quiet: bool = False


def test_flags_of_a_config_parse_back_to_it_and_name_only_what_changed():
    import tyro

    changed = Outer(steps=3, inner=Inner(hidden=(8, 8, 8), fused=False), quiet=True)
    flags = entrypoint.flags_of(changed)
    assert flags == ["--steps", "3", "--inner.hidden", "8", "8", "8", "--inner.no-fused", "--quiet"]
    assert tyro.cli(Outer, args=flags) == changed
    assert entrypoint.flags_of(Outer()) == [] and entrypoint.flags_of(Inner(fused=False), "sac") == ["--sac.no-fused"]
    every = entrypoint.flags_of(Outer(), changed_only=False)
    assert "--steps" in every and "--inner.fused" in every and tyro.cli(Outer, args=every) == Outer()
