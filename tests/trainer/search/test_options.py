"""The search options both searching commands embed: flat flags, one set of checks, one settings builder."""

import pytest
import tyro

from vlc_service.checkpoint_files import default_checkpoint
from vlc_trainer.bench.optimize_options import OptimizeBench
from vlc_trainer.harden_cli import Args as HardenArgs
from vlc_trainer.search.options import SearchOptions

FLAGS = ["--plan-space", "waypoints", "--segments", "3", "--hold", "7", "--population", "6", "--generations", "2",
         "--sigma", "0.3", "--frame-every", "2", "--workers", "0", "--server-threads", "2"]  # fmt: skip
PARSED = SearchOptions(plan_space="waypoints", segments=3, hold=7, population=6, generations=2, sigma=0.3,
                       frame_every=2, workers=0, server_threads=2)  # fmt: skip


def test_both_commands_keep_the_search_flags_unprefixed_and_parse_them_alike():
    bench = tyro.cli(OptimizeBench, args=[*FLAGS, "--budgets", "1", "2"])
    harden = tyro.cli(HardenArgs, args=["--checkpoint", str(default_checkpoint()), "--data", "d", *FLAGS])
    assert bench.search == harden.search == PARSED


def test_the_settings_carry_the_options_and_the_callers_budgets_and_seed():
    settings = PARSED.settings((1, 2), seed=7)
    assert (settings.space.segments, settings.space.hold, settings.space.kind) == (3, 7, "waypoints")
    assert (settings.population, settings.generations, settings.sigma) == (6, 2, 0.3)
    assert (settings.budgets, settings.seed) == ((1, 2), 7)
    assert PARSED.description == "waypoints plans of 3 segments x 7 steps"


@pytest.mark.parametrize("bad", [dict(population=1), dict(generations=0), dict(segments=0), dict(hold=0),
                                 dict(frame_every=0), dict(workers=-1), dict(server_threads=0)])  # fmt: skip
def test_bad_search_options_are_refused_with_their_flag_named(bad):
    flag = "--" + next(iter(bad)).replace("_", "-")
    with pytest.raises(ValueError, match=flag):
        SearchOptions(**bad)
