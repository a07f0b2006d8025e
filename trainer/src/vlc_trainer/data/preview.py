"""A contact sheet of a dataset: a row per episode (first, middle and last frames), to look at.

python -m vlc_trainer.data.preview DIR [--out DIR/preview.png] [--max-episodes 16]
"""

from __future__ import annotations

import argparse
import pathlib

import numpy as np
from PIL import Image, ImageDraw

from vlc_trainer.data.dataset import Dataset

COLUMNS = 5  # frames per episode, evenly spaced from the first to the last


def contact_sheet(data: Dataset, max_episodes: int = 16) -> Image.Image:
    rows = []
    for record in data.records[:max_episodes]:
        frames = data.load(record).frames  # (F, H, W, 3)
        picks = np.linspace(0, len(frames) - 1, COLUMNS).round().astype(int)
        row = np.concatenate([frames[i] for i in picks], axis=1)  # (H, COLUMNS * W, 3)
        label = np.full((14, row.shape[1], 3), 255, np.uint8)
        rows.append((np.concatenate([label, row], axis=0), record))
    sheet = Image.fromarray(np.concatenate([r for r, _ in rows], axis=0))
    draw = ImageDraw.Draw(sheet)
    y = 0
    for row, record in rows:
        outcome = "success" if record.success else "failure"
        draw.text((2, y + 1), f"{record.id}  {outcome}, {record.length} steps", fill=(0, 0, 0))
        y += row.shape[0]
    return sheet


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("root", type=pathlib.Path)
    parser.add_argument("--out", type=pathlib.Path, default=None)
    parser.add_argument("--max-episodes", type=int, default=16)
    args = parser.parse_args()
    out = args.out or args.root / "preview.png"
    contact_sheet(Dataset(args.root), args.max_episodes).save(out)
    print(f"preview: {out}")


if __name__ == "__main__":
    main()
