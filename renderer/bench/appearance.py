"""Per-photo appearance codes on and off, same runs side by side: held-out PSNR, SSIM and LPIPS.

Sets: fox (given poses, 400 px, ../shared/datasets) trained for --seconds; the built-in room with a third of its
training photos made 0.35x as bright, trained for --steps. Each trains once without codes and once with
--appearance 8, then evaluates with the most typical photo's look. Writes bench-out/appearance/results.json.

    python -m instantxr.renderer.bench.appearance --sets fox --seconds 120
    python -m instantxr.renderer.bench.appearance --sets room-darkened --steps 1000
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
from pathlib import Path

import numpy as np
from PIL import Image

from ..artifact import read_transforms
from ..example import write_example
from ..nerf.data import load_views
from ..nerf.evaluate import evaluate_views, lpips_or_none
from ..nerf.train import TrainConfig, Trainer
from ..reconstruct import ReconstructOptions, reconstruct
from .nerf import DATASETS


def fox(tmp: Path) -> Path:
    reconstruct(DATASETS / "fox", tmp / "fox", ReconstructOptions(max_side=400))
    return tmp / "fox"


def room_darkened(tmp: Path) -> Path:
    write_example(tmp / "photos", n_views=24, width=160, height=120)
    reconstruct(tmp / "photos", tmp / "room")
    train = [f for f in read_transforms(tmp / "room" / "transforms.json").frames if f.split == "train"]
    for f in train[::3]:  # a third of the training photos, a stop and a half darker
        p = tmp / "room" / f.file_path
        Image.fromarray((np.asarray(Image.open(p).convert("RGB"), np.float32) * 0.35).astype(np.uint8)).save(p)
    return tmp / "room"


SETS = {"fox": fox, "room-darkened": room_darkened}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sets", default="fox")
    ap.add_argument("--seconds", type=float, default=math.inf)
    ap.add_argument("--steps", type=int, default=10_000_000)
    ap.add_argument("--views", type=int, default=3, help="held-out views evaluated")
    ap.add_argument("--out", default="bench-out/appearance")
    a = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in a.sets.split(","):
            scene = SETS[name](Path(tmp))
            views = load_views(scene, "test", None, a.views)
            for dim in (0, 8):
                t = Trainer(scene, TrainConfig(max_seconds=a.seconds, max_steps=a.steps, val_every=1e9, appearance=dim))
                t.run(on_progress=lambda s: None)
                with t.baked():
                    r = evaluate_views(t.field, t.sampler, t.cfg.render, views, lpips=lpips_or_none(t.dev))
                rows.append({"set": name, "appearance": dim, "steps": t.step, "train_seconds": t.train_seconds,
                             **{k: r[k] for k in ("psnr", "ssim", "lpips", "ms_per_frame", "samples_per_ray")}})
                print(json.dumps(rows[-1]), flush=True)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
