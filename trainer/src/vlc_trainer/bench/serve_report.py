"""The markdown `vlc-bench serve` prints for BENCHMARKS.md, from its results dict."""

from __future__ import annotations

from typing import Any


def print_rerun(rerun: dict[str, Any]) -> None:
    cells = ", ".join(f"{m} {v}" for m, v in rerun["steps_per_s"].items())
    costs = ", ".join(f"{m} {v}%" for m, v in rerun["cost_vs_off_pct"].items())
    print(f"\nRerun view, {rerun['actors']} actors closed loop, steps/s (medians): {cells}; cost vs off: {costs} "
          "(goal <= 5%)")  # fmt: skip
    cells = ", ".join(f"{m} {v}" for m, v in rerun["server_cpu_ms_per_step"].items())
    costs = ", ".join(f"{m} {v:+}%" for m, v in rerun["cpu_cost_vs_off_pct"].items())
    print(f"Server CPU ms per step (medians, all its threads): {cells}; extra vs off: {costs}")


def print_table(results: dict[str, Any]) -> None:
    where = f"in {results['actor_processes']} processes" if results.get("actor_processes") else "as threads"
    runs = f"{results.get('device', 'cpu')}, --graph {results.get('graph', 'eager')}" + (
        ", bf16" if results.get("bf16") else "")  # fmt: skip
    print(f"\n## vlc-server ({results['model']}, {runs}, {results['threads']} torch thread(s), "
          f"--batch-delay-ms {results['batch_delay_ms']}, actors {where}; medians)")  # fmt: skip
    print("| actors | bus p50 / p99 ms | floor p50 / p99 ms | bus steps/s: closed loop / pipelined | floor steps/s "
          "| re-encode steps/s: per actor / batched | bus (closed / pipelined) vs the faster re-encode |")  # fmt: skip
    print("|---|---|---|---|---|---|---|")
    for r in results["rows"]:
        base = max(r["reencode_steps_per_s"], r["reencode_batched_steps_per_s"])
        print(
            f"| {r['actors']} | {r['bus_p50_ms']} / {r['bus_p99_ms']} | {r['floor_p50_ms']} / {r['floor_p99_ms']} "
            f"| {r['bus_steps_per_s']} / {r['bus_pipelined_steps_per_s']} | {r['floor_steps_per_s']} "
            f"| {r['reencode_steps_per_s']} / {r['reencode_batched_steps_per_s']} "
            f"| {r['bus_steps_per_s'] / base:.1f}x / {r['bus_pipelined_steps_per_s'] / base:.1f}x |"
        )
    for name in ("http", "ray"):
        if f"{name}_steps_per_s" in results["rows"][0]:
            print_peers(results["rows"], name)
    one = results["rows"][0]
    print(f"bus p50 at 1 actor vs goal 1.3 x floor + 1 ms: {one['bus_p50_ms']} vs "
          f"{1.3 * one['floor_p50_ms'] + 1:.2f} ms")  # fmt: skip
    lat = results["latency_by_step"]
    print(f"latency p50, steps 5-15 vs the last steps of a {lat['steps']}-step episode: "
          f"{lat['p50_ms_steps_5_15']} vs {lat['p50_ms_last_steps']} ms")  # fmt: skip
    mem = results["memory"]
    print(f"{mem['episodes']} live episodes of {mem['steps_each']} steps: cached state {mem['state_kb_per_episode']} KB "
          f"per episode (features: {mem['feature_kb_per_step']} KB per step, buffers grown by doubling); "
          f"server RSS {mem['rss_base_mb']} -> {mem['rss_open_mb']} MB, {mem['rss_kb_per_episode']} KB per episode "
          f"({mem['rss_kb_per_episode_second_half']} over the second half)")  # fmt: skip


def print_peers(rows: list[dict[str, Any]], name: str) -> None:
    """Ours against a reward server a user would otherwise deploy (same model, actors, steps)."""
    label = {"http": "HTTP", "ray": "Ray Serve"}[name]
    print(f"\n| actors | ours p50 / p99 ms | {label} p50 / p99 ms | ours steps/s: closed / pipelined "
          f"| {label} steps/s: closed / pipelined | ours vs {label}: closed / pipelined |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['actors']} | {r['bus_p50_ms']} / {r['bus_p99_ms']} | {r[name + '_p50_ms']} / {r[name + '_p99_ms']} "
              f"| {r['bus_steps_per_s']} / {r['bus_pipelined_steps_per_s']} "
              f"| {r[name + '_steps_per_s']} / {r[name + '_pipelined_steps_per_s']} "
              f"| {r['bus_steps_per_s'] / r[name + '_steps_per_s']:.1f}x "
              f"/ {r['bus_pipelined_steps_per_s'] / r[name + '_pipelined_steps_per_s']:.1f}x |")  # fmt: skip
