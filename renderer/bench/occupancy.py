"""`make bench-occupancy`: what each regulariser does to the samples a ray costs, and to the picture.

Fog in front of the walls is what kept the room's occupancy grid loose: a ray marched through it, so it took
36-70 samples where lego's take 6. For each variant (the baseline before the opaque prior, mip-NeRF 360's
distortion loss, an opacity penalty on the air, a higher grid threshold, a faster grid decay, the opaque prior,
near-camera gradient scaling, combinations, and today's defaults) and each seed, the same scene is trained for
the same step budgets (steps, not seconds: the machine is shared) and the held-out views give samples per ray,
PSNR and, for the room (whose true depth is known), the depth's median relative error and the share of pixels
over 90% opaque. Writes bench-out/occupancy/results.json and occupancy.png.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import torch

from ..artifact import read_manifest
from ..nerf.data import load_views
from ..nerf.evaluate import evaluate_views
from ..nerf.render import render_view
from ..nerf.train import TrainConfig, Trainer
from . import machine
from .nerf import prepare

# What training did before the opaque prior: every other variant is this plus its own options.
BEFORE = {"opaque_weight": 0.0, "near_gradient": 0.0, "grid_threshold": 0.01}
VARIANTS = {
    "default": None,  # today's TrainConfig, whatever it is
    "baseline": {},  # BEFORE
    "distortion 1e-3": {"distortion_weight": 1e-3},
    "distortion 1e-2": {"distortion_weight": 1e-2},
    "sparsity 1e-3": {"sparsity_weight": 1e-3},
    "sparsity 1e-2": {"sparsity_weight": 1e-2},
    "threshold 0.05": {"grid_threshold": 0.05},
    "decay 0.8": {"grid_decay": 0.8},
    "distortion 1e-2 + sparsity 1e-2": {"distortion_weight": 1e-2, "sparsity_weight": 1e-2},
    "near gradient": {"near_gradient": 0.5},
    "opaque": {"opaque_weight": 0.05},
    "opaque from step 0": {"opaque_weight": 0.05, "opaque_after": 0},
    "opaque + near gradient": {"opaque_weight": 0.05, "near_gradient": 0.5},
    "opaque + near gradient + threshold 0.05": {"opaque_weight": 0.05, "near_gradient": 0.5, "grid_threshold": 0.05},
    "opaque + near gradient + threshold 0.05 + distortion 1e-3": {
        "opaque_weight": 0.05, "near_gradient": 0.5, "grid_threshold": 0.05, "distortion_weight": 1e-3},
}


def overrides_of(name: str) -> dict:
    v = VARIANTS[name]
    return {} if v is None else {**BEFORE, **v}


def depth_error(scene: Path, trainer: Trainer, depth_dir: Path, views) -> tuple[float, float]:
    """Median relative error of the axis depth against the room's truth, over pixels the field hits (over 90%
    opaque: the depth test's rule), and the fraction it hits (a closed room: all)."""
    scale = read_manifest(scene).metres_to_scene
    errs, hits = [], []
    for i, name in enumerate(views.names):
        out = render_view(trainer.field, trainer.sampler, trainer.cfg.render, views.cameras[i], views.c2w[i])
        gt = np.load(depth_dir / (name.rsplit("/", 1)[-1][:-4] + ".npy"))
        hit = out["opacity"].numpy() > 0.9
        hits.append(hit.mean())
        errs.append(np.abs(out["depth"].numpy()[hit] / scale - gt[hit]) / gt[hit])
    rel = np.concatenate(errs) if errs else np.zeros(0)
    return (float(np.median(rel)) if rel.size else float("nan")), float(np.mean(hits))


def run_variant(name: str, scene: Path, steps: list[int], views: int, depth_dir, seed: int = 0) -> dict:
    torch.manual_seed(seed)
    cfg = TrainConfig(max_steps=max(steps), val_every=1e9, seed=seed)
    overrides = overrides_of(name)
    t = Trainer(scene, dataclasses.replace(cfg, **overrides))
    test = load_views(scene, "test", None, views)
    rows = []
    for s in steps:
        t0 = time.perf_counter()
        t.run(on_progress=lambda _: None, until=s)  # one schedule: the largest budget's
        r = evaluate_views(t.field, t.sampler, t.cfg.render, test)  # the finer grid baked at the end
        coarse = evaluate_views(t.field, t.grid, t.cfg.render, test)
        row = {"steps": s, "train_seconds": round(t.train_seconds, 1), "psnr": round(r["psnr"], 2),
               "samples_per_ray": round(r["samples_per_ray"], 2), "ms_per_frame": round(r["ms_per_frame"], 1),
               "occupied": round(float(t.grid.occupied.float().mean()), 4),
               "training_grid": {k: round(coarse[k], 2) for k in ("psnr", "samples_per_ray", "ms_per_frame")}}
        if depth_dir is not None:
            err, hit = depth_error(scene, t, depth_dir, test)
            row["depth_median_rel_error"], row["hit"] = round(err, 4), round(hit, 3)
        print(f"{name:34s} seed {seed} {s:5d} steps ({time.perf_counter() - t0:5.0f} s): {json.dumps(row)}",
              flush=True)
        rows.append(row)
        t.field.train()
    return {"variant": name, "seed": seed, "overrides": overrides, "evals": rows}


def plot(results: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(results["runs"]), figsize=(6.5 * len(results["runs"]), 4.5), squeeze=False)
    for ax, run in zip(axes[0], results["runs"], strict=True):
        for v in run["variants"]:
            e = v["evals"][-1]
            ax.scatter(e["samples_per_ray"], e["psnr"])
            depth = f", depth {e['depth_median_rel_error']:.2f}" if "depth_median_rel_error" in e else ""
            label = f"{v['variant']} s{v.get('seed', 0)}{depth}"
            ax.annotate(label, (e["samples_per_ray"], e["psnr"]), fontsize=7)
            if "training_grid" in e:  # the same model on the grid it trained with
                g = e["training_grid"]
                ax.scatter(g["samples_per_ray"], g["psnr"], marker="x")
                ax.annotate(f"{label}, training grid", (g["samples_per_ray"], g["psnr"]), fontsize=7)
        ax.set(xlabel="field samples per ray (held-out views)", ylabel="PSNR (dB)", xscale="log",
               title=f"{run['dataset']} after {run['steps'][-1]} steps")
    machine.save_figure(fig, results, path)


def parser(doc: str, out: str) -> argparse.ArgumentParser:
    """The options every training sweep over data sets, variants and seeds takes (this one and bench-proposal)."""
    p = argparse.ArgumentParser(description=doc)
    p.add_argument("--out", default=out)
    p.add_argument("--datasets", default="example,lego200,fox")
    p.add_argument("--steps", default="400,1500", help="evaluate after these steps of one schedule (the largest)")
    p.add_argument("--views", type=int, default=4, help="first N test views")
    p.add_argument("--seeds", default="0", help="comma-separated seeds: each variant is trained once per seed "
                   "(the room's depth error differs several-fold between seeds at 1500 steps)")
    p.add_argument("--max-side", type=int, default=400, help="real sets: longest photo side in the artifact")
    return p


def sweep(a, run_variant, plot, figure: str) -> None:
    """Every variant of every data set, once per seed; results.json and the figure rewritten after each.
    run_variant(name, scene, steps, views, depth_dir, seed) -> the variant's record."""
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    steps = [int(s) for s in a.steps.split(",")]
    results = {"machine": machine.describe(), "runs": []}
    for ds in a.datasets.split(","):
        scene = prepare(ds, out / "scenes", a.max_side)
        if scene is None:
            continue
        depth_dir = out / "scenes" / "example-photos" / "depth" if ds == "example" else None
        run = {"dataset": ds, "steps": steps, "variants": []}
        results["runs"].append(run)
        for name in a.variants.split(","):
            for seed in (int(x) for x in a.seeds.split(",")):
                run["variants"].append(run_variant(name, scene, steps, a.views, depth_dir, seed))
            (out / "results.json").write_text(json.dumps(results, indent=1))
            plot(results, out / figure)
    print(f"wrote {out / 'results.json'} and {out / figure}")


def main(argv=None) -> None:
    p = parser(__doc__, "bench-out/occupancy")
    p.add_argument("--variants", default=",".join(VARIANTS), help="comma-separated names of VARIANTS")
    a = p.parse_args(argv)
    sweep(a, run_variant, plot, "occupancy.png")


if __name__ == "__main__":
    main()
