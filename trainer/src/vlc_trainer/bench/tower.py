"""`vlc-bench tower`: what each image tower costs per frame, on this machine (or a GPU: --device).

Times the frozen part as vlc-features and the server run it (uint8 frames in, features out;
for CLIP the resize to its input size included), the median over repeats per thread count
and batch size, and counts its FLOPs per frame (torch's FlopCounterMode). A CLIP architecture
is built by open_clip with random weights (its cost does not depend on their values), saved
to a temporary local directory and loaded through `--model.clip-path`, the path a user's
downloaded weights take. Ratios are against the first tower in the same run.
"""

from __future__ import annotations

import json
import pathlib
import statistics
import tempfile
import time
from typing import Any

import torch
from torch.utils.flop_counter import FlopCounterMode

from vlc_service.devices import torch_device
from vlc_service.model import Critic, ModelConfig
from vlc_service.model.config import EFFICIENTNETS
from vlc_trainer.bench.options import TowerBench
from vlc_trainer.bench.results import write_json

CAPTIONS = [f"push the button number {i}" for i in range(16)]


def run(bench: TowerBench) -> dict[str, Any]:
    device = torch_device(bench.device)
    rows, text_rows = [], []
    with tempfile.TemporaryDirectory(prefix="vlc-bench-tower-") as tmp:
        for name in bench.towers:
            critic, text = build(name, pathlib.Path(tmp), device)
            flops = frame_flops(critic, bench.frame_size, device)
            for threads in bench.threads:
                torch.set_num_threads(threads)
                for batch in bench.batch_sizes:
                    ms = median_ms_per_frame(critic, batch, bench, device)
                    rows.append({"tower": name, "gflops_per_frame": round(flops / 1e9, 3), "threads": threads,
                                 "batch": batch, "ms_per_frame": round(ms, 2), "frames_per_s": round(1000 / ms, 1)})  # fmt: skip
                if text is not None:
                    text_rows.append({"tower": name, "threads": threads, "ms_per_caption": round(text(), 2)})
    baseline = {(r["threads"], r["batch"]): r["ms_per_frame"] for r in rows if r["tower"] == bench.towers[0]}
    for row in rows:
        row["x_first"] = round(row["ms_per_frame"] / baseline[(row["threads"], row["batch"])], 2)
    results = {"device": str(device), "frame_size": bench.frame_size, "repeats": bench.repeats, "rows": rows,
               "text": text_rows}  # fmt: skip
    report(results, bench)
    write_json(bench.json_out, results)
    return results


def build(name: str, tmp: pathlib.Path, device: torch.device):
    """The critic of tower `name` (its frozen part is what is timed) and, for CLIP, a timer of its text tower."""
    torch.manual_seed(0)
    if name in EFFICIENTNETS:
        return Critic(ModelConfig(image_encoder=name, text_encoder="hashed")).to(device).eval(), None
    path = pathlib.Path(name) if pathlib.Path(name).is_dir() else random_open_clip_dir(name, tmp / name)
    critic = Critic(ModelConfig(image_encoder="clip", text_encoder="hashed", clip_path=str(path))).to(device).eval()
    from vlc_service.model.clip import local_clip

    clip = local_clip(path)

    def text_ms() -> float:  # uncached: the cost of a caption the server has not seen
        with torch.no_grad():
            clip._embed_text(CAPTIONS[:2])  # warm-up
            times = []
            for _ in range(3):
                start = time.perf_counter()
                clip._embed_text(CAPTIONS)
                times.append((time.perf_counter() - start) * 1000 / len(CAPTIONS))
        return statistics.median(times)

    return critic, text_ms


def random_open_clip_dir(name: str, path: pathlib.Path) -> pathlib.Path:
    """open_clip's built-in architecture `name` with random weights, in open_clip's local-dir format."""
    import open_clip
    import safetensors.torch
    from open_clip.constants import HF_CONFIG_NAME, HF_SAFE_WEIGHTS_NAME

    model_cfg = open_clip.get_model_config(name)
    if model_cfg is None:
        raise ValueError(f"unknown open_clip architecture {name!r}; e.g. ViT-B-32, ViT-B-16, ViT-L-14")
    path.mkdir(parents=True)
    (path / HF_CONFIG_NAME).write_text(json.dumps({"model_cfg": model_cfg}))
    model = open_clip.create_model(name)  # no `pretrained`: random weights, nothing downloaded
    safetensors.torch.save_file(model.state_dict(), str(path / HF_SAFE_WEIGHTS_NAME))
    return path


def frames(n: int, size: int, device: torch.device) -> torch.Tensor:
    g = torch.Generator().manual_seed(n)
    return torch.randint(0, 256, (n, size, size, 3), dtype=torch.uint8, generator=g).to(device)  # (n, S, S, 3)


def frame_flops(critic: Critic, size: int, device: torch.device) -> int:
    counter = FlopCounterMode(display=False)
    with counter, torch.no_grad():
        critic.encode_frozen(frames(1, size, device))
    return counter.get_total_flops()


def median_ms_per_frame(critic: Critic, batch: int, bench: TowerBench, device: torch.device) -> float:
    x = frames(batch, bench.frame_size, device)
    with torch.inference_mode():
        critic.encode_frozen(x)  # warm-up
        times = []
        for _ in range(bench.repeats):
            if device.type == "cuda":
                torch.cuda.synchronize()
            start = time.perf_counter()
            critic.encode_frozen(x)
            if device.type == "cuda":
                torch.cuda.synchronize()
            times.append((time.perf_counter() - start) * 1000 / batch)
    return statistics.median(times)


def report(results: dict[str, Any], bench: TowerBench) -> None:
    print(f"\n## image towers' frozen part per frame ({bench.frame_size} px frames, {results['device']}, "
          f"median of {bench.repeats})")  # fmt: skip
    print(f"| tower | GFLOPs / frame | torch threads | batch | ms / frame | frames/s | x {bench.towers[0]} |")
    print("|---|---|---|---|---|---|---|")
    for r in results["rows"]:
        print(f"| {r['tower']} | {r['gflops_per_frame']} | {r['threads']} | {r['batch']} | {r['ms_per_frame']} | "
              f"{r['frames_per_s']} | {r['x_first']} |")  # fmt: skip
    for r in results["text"]:
        print(f"\n{r['tower']} text tower, {r['threads']} thread(s): {r['ms_per_caption']} ms per new caption "
              "(in a batch of 16; then cached)")  # fmt: skip
