"""vlc-bench help times real console scripts: --help exits 0, a bad argument exits 2."""

from vlc_trainer.bench.help import run
from vlc_trainer.bench.options import HelpBench


def test_help_times_each_command_and_checks_its_exit_codes(tmp_path, capsys):
    rows = run(HelpBench(commands=("vlc-router", "vlc-score"), repeats=1, json_out=tmp_path / "h.json"))
    assert [r["command"] for r in rows] == ["vlc-router", "vlc-score"]
    assert all(r["help_exit"] == 0 and r["bad_argument_exit"] == 2 and r["help_min_s"] > 0 for r in rows)
    assert "| `vlc-score` |" in capsys.readouterr().out and (tmp_path / "h.json").exists()
