"""`vlc-bench help`: how long each command takes to answer --help, and a bad argument.

Each is a fresh process of the installed console script, as a user types it; the minimum of
the repeats is reported (noise on a shared machine only adds), with the median beside it.
"""

from __future__ import annotations

import pathlib
import statistics
import subprocess
import sys
import time
from typing import Any

from vlc_trainer.bench.options import HelpBench
from vlc_trainer.bench.results import config_json, write_json


def timed(argv: list[str]) -> tuple[float, int]:
    start = time.perf_counter()
    done = subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=300)
    return time.perf_counter() - start, done.returncode


def run(bench: HelpBench) -> list[dict[str, Any]]:
    bin_dir = pathlib.Path(sys.executable).parent
    rows = []
    for command in bench.commands:
        row: dict[str, Any] = {"command": command}
        for case, argv in (("help", ["--help"]), ("bad_argument", ["--no-such-option"])):
            runs = [timed([str(bin_dir / command), *argv]) for _ in range(bench.repeats)]
            row[f"{case}_min_s"] = round(min(t for t, _ in runs), 3)
            row[f"{case}_median_s"] = round(statistics.median(t for t, _ in runs), 3)
            row[f"{case}_exit"] = runs[0][1]
        rows.append(row)
    print(f"\n## --help and a bad argument: seconds (min / median of {bench.repeats}, a fresh process each)\n")
    print("| command | --help | bad argument (exit 2) |\n|---|---|---|")
    for r in rows:
        print(f"| `{r['command']}` | {r['help_min_s']:.2f} / {r['help_median_s']:.2f} "
              f"| {r['bad_argument_min_s']:.2f} / {r['bad_argument_median_s']:.2f} (exit {r['bad_argument_exit']}) |")  # fmt: skip
    print(f"\n(measured {time.strftime('%Y-%m-%d')})")
    write_json(bench.json_out, {"config": config_json(bench), "rows": rows})
    return rows
