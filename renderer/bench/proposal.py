"""`make bench-proposal`: the proposal sampler (nerf/proposal.py) against the occupancy grid, trained side by side.

An occupancy grid's samples per ray follow the scene (what its occupied cells cover before a ray is opaque); a
proposal sampler's are at most `fine` per ray, fewer once it is opaque (plus `coarse` proposal samples of a
small fraction of the work each). For
each data set and variant the same scene is trained for the same step budgets (steps, not seconds: the machine
is shared), with today's training defaults (the opaque prior, near-camera gradient scaling) either way, and the
held-out views give PSNR, field samples per ray, proposal samples per ray, ms per frame and, for the room,
the depth's median relative error; the grid's model is scored with the finer grid it renders with and, beside
it, the grid it trained with. Both render as the renderer does, in their fused C++ kernels. Writes
bench-out/proposal/results.json and proposal.png.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import torch

from ..artifact import read_manifest
from ..camera import tile_rays
from ..nerf import proposal
from ..nerf.data import gt_on_white, load_views
from ..nerf.metrics import psnr
from ..nerf.render import ray_bounds
from ..nerf.train import TrainConfig, Trainer
from . import occupancy

VARIANTS = {
    "grid": None,  # today's occupancy grid
    "proposal 64/16": proposal.ProposalConfig(coarse=64, fine=16),  # --sampler proposal (annealed, 1000 steps)
    "proposal 32/16": proposal.ProposalConfig(coarse=32, fine=16),
    "proposal 64/16 no anneal": proposal.ProposalConfig(coarse=64, fine=16, anneal_steps=0),
    "proposal 64/8": proposal.ProposalConfig(coarse=64, fine=8),
    "proposal 128/8": proposal.ProposalConfig(coarse=128, fine=8),
}


@torch.no_grad()
def evaluate(trainer: Trainer, views, depth_dir: Path | None) -> dict:
    """PSNR on white, field (and proposal) samples per ray, ms per frame, and the room's depth error."""
    trainer.field.eval()
    scores, times, samples, pixels, hit_rays, errs = [], [], 0, 0, 0, []
    scale = read_manifest(trainer.scene).metres_to_scene
    for i, k in enumerate(views.cameras):
        o, d, axis = tile_rays(k, views.c2w[i], None)
        t0 = time.perf_counter()
        out = trainer.render_infer(o, d, torch.ones(1, 3))
        times.append(time.perf_counter() - t0)
        scores.append(psnr(out.rgb.clamp(0, 1).reshape(k.h, k.w, 3), gt_on_white(views.image(i))))
        samples, pixels = samples + out.n_samples, pixels + o.shape[0]
        near, far = ray_bounds(trainer.field, o, d, trainer.cfg.render)
        hit_rays += int((far > near).sum())
        if depth_dir is not None:
            gt = np.load(depth_dir / (views.names[i].rsplit("/", 1)[-1][:-4] + ".npy")).reshape(-1)
            hit = out.opacity.numpy() > 0.9
            errs.append(np.abs((out.depth * axis).numpy()[hit] / scale - gt[hit]) / gt[hit])
    pcfg = trainer.proposal.cfg if trainer.proposal is not None else None
    row = {"psnr": round(float(np.mean(scores)), 2), "samples_per_ray": round(samples / pixels, 2),
           "proposal_samples_per_ray": round(hit_rays / pixels * pcfg.coarse, 2) if pcfg else 0,
           "ms_per_frame": round(1000 * float(np.median(times)), 1)}
    if errs:
        row["depth_median_rel_error"] = round(float(np.median(np.concatenate(errs))), 4)
    return row


def run_variant(name: str, scene: Path, steps: list[int], views: int, depth_dir, seed: int) -> dict:
    torch.manual_seed(seed)
    pcfg = VARIANTS[name]
    sampler = {"sampler": "grid"} if pcfg is None else {"sampler": "proposal", "proposal": pcfg}
    t = Trainer(scene, TrainConfig(max_steps=max(steps), val_every=1e9, seed=seed, **sampler))
    test = load_views(scene, "test", None, views)
    rows = []
    for s in steps:
        t.run(on_progress=lambda _: None, until=s)  # one schedule: the largest budget's
        row = {"steps": s, "train_seconds": round(t.train_seconds, 1), **evaluate(t, test, depth_dir)}
        if pcfg is None:  # the same model with the grid it trained with, beside the finer one it renders with
            baked, t.render_grid = t.render_grid, None
            row["training_grid"] = evaluate(t, test, depth_dir)
            t.render_grid = baked
        print(f"{name:16s} seed {seed} {s:5d} steps: {json.dumps(row)}", flush=True)
        rows.append(row)
        t.field.train()
    return {"variant": name, "seed": seed, "config": None if pcfg is None else dataclasses.asdict(pcfg),
            "evals": rows}


def main(argv=None) -> None:
    p = occupancy.parser(__doc__, "bench-out/proposal")
    p.add_argument("--variants", default="grid,proposal 64/16", help="comma-separated names of VARIANTS")
    occupancy.sweep(p.parse_args(argv), run_variant, occupancy.plot, "proposal.png")


if __name__ == "__main__":
    main()
