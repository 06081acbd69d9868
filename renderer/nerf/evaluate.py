"""Held-out evaluation: PSNR and SSIM of rendered views against the photos
(RGBA photos on a white background, the NeRF-synthetic convention)."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from ..artifact import atomic_write_text
from . import checkpoint
from .data import gt_on_white, load_views
from .metrics import psnr, ssim
from .render import render_view
from .train import pick_device


def evaluate_views(field, grid, rcfg, views, save: Path | None = None) -> dict:
    scores, times, samples = [], [], 0
    for i, k in enumerate(views.cameras):
        t0 = time.perf_counter()
        out = render_view(field, grid, rcfg, k, views.c2w[i], white_bg=True)
        times.append(time.perf_counter() - t0)
        gt = gt_on_white(views.image(i))
        scores.append((psnr(out["rgb"], gt), ssim(out["rgb"], gt)))
        samples += out["samples"]
        if save:
            save.mkdir(parents=True, exist_ok=True)
            Image.fromarray((out["rgb"].cpu().numpy() * 255 + 0.5).astype(np.uint8)).save(save / f"{i:03d}.png")
    k = views.cameras[0]
    return {"views": len(scores), "psnr": float(np.mean([s[0] for s in scores])),
            "ssim": float(np.mean([s[1] for s in scores])), "ms_per_frame": 1000 * float(np.median(times)),
            "samples_per_ray": samples / views.pixels.shape[0], "width": k.w, "height": k.h,
            "sizes": views.size_text()}


@torch.no_grad()
def evaluate(scene: Path, split: str = "test", limit=None, max_side=None, device="auto", save=None) -> dict:
    dev = pick_device(device)
    field, grid, rcfg, _ = checkpoint.load(scene / "model.pt", dev)
    views = load_views(scene, split, max_side, limit).to(dev)
    res = {"split": split, **evaluate_views(field, grid, rcfg, views, save), "device": str(dev)}
    atomic_write_text(scene / f"eval_{split}.json", json.dumps(res, indent=1))
    return res
