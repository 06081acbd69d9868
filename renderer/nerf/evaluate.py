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
    for i in range(views.images.shape[0]):
        t0 = time.perf_counter()
        out = render_view(field, grid, rcfg, views.intrinsics, views.c2w[i], white_bg=True)
        times.append(time.perf_counter() - t0)
        gt = gt_on_white(views.images[i])
        scores.append((psnr(out["rgb"], gt), ssim(out["rgb"], gt)))
        samples += out["samples"]
        if save:
            save.mkdir(parents=True, exist_ok=True)
            Image.fromarray((out["rgb"].cpu().numpy() * 255 + 0.5).astype(np.uint8)).save(save / f"{i:03d}.png")
    n = len(scores)
    k = views.intrinsics
    return {"views": n, "psnr": float(np.mean([s[0] for s in scores])), "ssim": float(np.mean([s[1] for s in scores])),
            "ms_per_frame": 1000 * float(np.median(times)), "samples_per_ray": samples / (n * k.w * k.h),
            "width": k.w, "height": k.h}


@torch.no_grad()
def evaluate(scene: Path, split: str = "test", limit=None, max_side=None, device="auto", save=None) -> dict:
    dev = pick_device(device)
    field, grid, rcfg, _ = checkpoint.load(scene / "model.pt", dev)
    views = load_views(scene, split, max_side, limit)
    views.images, views.c2w = views.images.to(dev), views.c2w.to(dev)
    res = {"split": split, **evaluate_views(field, grid, rcfg, views, save), "device": str(dev)}
    atomic_write_text(scene / f"eval_{split}.json", json.dumps(res, indent=1))
    return res
