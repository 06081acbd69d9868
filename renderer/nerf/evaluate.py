"""Held-out evaluation: PSNR, SSIM and LPIPS of rendered views against the photos (RGBA photos on a white
background, the NeRF-synthetic convention), and, to look at, truth | render | error side by side."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from ..artifact import atomic_write_text
from . import checkpoint
from . import lpips as lpips_weights
from .data import gt_on_white, load_views
from .metrics import psnr, ssim
from .render import render_view
from .train import pick_device

ERROR_GAIN = 4.0  # the error panel shows |render - truth| this many times brighter: small errors stay visible


def side_by_side(truth: torch.Tensor, render: torch.Tensor) -> Image.Image:
    """truth | render | error (absolute difference, amplified), one image [h, 3w, 3]."""
    err = ((render - truth).abs() * ERROR_GAIN).clamp(0, 1)
    row = torch.cat([truth, render, err], dim=1).cpu().numpy()
    return Image.fromarray((row * 255 + 0.5).astype(np.uint8))


def evaluate_views(field, grid, rcfg, views, save: Path | None = None, lpips=None) -> dict:
    """Render each view; lpips: an LPIPS instance, or None (its weights not installed: no LPIPS)."""
    scores, times, samples = [], [], 0
    for i, k in enumerate(views.cameras):
        t0 = time.perf_counter()
        out = render_view(field, grid, rcfg, k, views.c2w[i], white_bg=True)
        times.append(time.perf_counter() - t0)
        gt = gt_on_white(views.image(i))
        scores.append((psnr(out["rgb"], gt), ssim(out["rgb"], gt), lpips(out["rgb"], gt) if lpips else np.nan))
        samples += out["samples"]
        if save:
            save.mkdir(parents=True, exist_ok=True)
            Image.fromarray((out["rgb"].cpu().numpy() * 255 + 0.5).astype(np.uint8)).save(save / f"{i:03d}.png")
            side_by_side(gt, out["rgb"]).save(save / f"{i:03d}_truth_render_error.png")
    k = views.cameras[0]
    mean = lambda j: float(np.mean([s[j] for s in scores]))  # noqa: E731
    return {"views": len(scores), "psnr": mean(0), "ssim": mean(1), "lpips": mean(2) if lpips else None,
            "ms_per_frame": 1000 * float(np.median(times)), "samples_per_ray": samples / views.pixels.shape[0],
            "width": k.w, "height": k.h, "sizes": views.size_text()}


def lpips_or_none(device) -> lpips_weights.LPIPS | None:
    """LPIPS when its weights are installed (make deps), else None: evaluation goes on without it."""
    return lpips_weights.LPIPS(device=device) if lpips_weights.available() else None


@torch.no_grad()
def evaluate(scene: Path, split: str = "test", limit=None, max_side=None, device="auto", save=None) -> dict:
    dev = pick_device(device)
    field, grid, rcfg, _ = checkpoint.load(scene / "model.pt", dev)
    views = load_views(scene, split, max_side, limit).to(dev)
    res = {"split": split, **evaluate_views(field, grid, rcfg, views, save, lpips_or_none(dev)), "device": str(dev)}
    atomic_write_text(scene / f"eval_{split}.json", json.dumps(res, indent=1))
    return res
