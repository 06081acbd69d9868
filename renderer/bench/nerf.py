"""`make bench-nerf`: time to PSNR, and render time against samples per ray and PSNR.

For each data set: reconstruct (poses are given, so no SfM), train once with
evaluations of the first N test views after 1, 2, 5 and 10 minutes of training
(evaluation time excluded), then render with the occupancy grid and without it
at several marching densities. Writes bench-out/nerf/results.json and plots.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch

from ..nerf.data import load_views
from ..nerf.evaluate import evaluate_views, lpips_or_none
from ..nerf.render import RenderConfig
from ..nerf.train import TrainConfig, Trainer
from ..reconstruct import ReconstructOptions, reconstruct
from . import machine

DATASETS = Path(__file__).resolve().parents[2].parent / "shared" / "datasets"


REAL = {"fox": "fox", "sceaux": "sceaux_castle"}  # real photo sets: fox posed, sceaux through SfM


def prepare(name: str, scenes: Path, max_side: int = 800) -> Path | None:
    """The scene artifact of a benchmark data set, or None when its data is absent. A real set's name with
    `-contracted` or `-bounded` after it forces its extent (reconstruct --unbounded / --bounded)."""
    out = scenes / name
    base, _, extent = name.partition("-")
    if base in REAL:
        src = DATASETS / REAL[base]
        if not src.exists():
            print(f"{name}: skipped, {src} is absent", file=sys.stderr)
            return None
        unbounded = {"": None, "contracted": True, "bounded": False}[extent]
        reconstruct(src, out, ReconstructOptions(max_side=max_side, unbounded=unbounded))
    elif name.startswith("lego"):
        src = DATASETS / "lego_400"
        if not src.exists():
            print(f"{name}: skipped, {src} is absent", file=sys.stderr)
            return None
        reconstruct(src, out, ReconstructOptions(max_side=int(name[4:])))
    elif name == "example":
        from ..example import write_example

        photos = scenes / "example-photos"
        if not (photos / "transforms.json").exists():
            write_example(photos)
        reconstruct(photos, out)
    else:
        raise SystemExit(f"unknown data set {name!r}")
    return out


def render_sweep(trainer: Trainer, views, n_views: int) -> list[dict]:
    """Render time and PSNR against samples per ray: marching densities, with and without the grid."""
    rows = []
    for use_grid in (True, False):
        for n_steps in (256, 512, 1024):
            if not use_grid and n_steps > 512:
                continue  # minutes per frame without empty-space skipping
            rcfg = RenderConfig(**{**trainer.cfg.render.__dict__, "n_steps": n_steps})
            r = evaluate_views(trainer.field, trainer.sampler if use_grid else None, rcfg, views.first(n_views))
            row = {"occupancy_grid": use_grid, "n_steps": n_steps, **r}
            print(f"  render grid={use_grid} steps={n_steps}: {r['samples_per_ray']:.1f} samples/ray, "
                  f"{r['ms_per_frame']:.0f} ms/frame, PSNR {r['psnr']:.2f}", flush=True)
            rows.append(row)
    return rows


def depth_error(t: Trainer, views, depth_dir: Path) -> float:
    """Median relative error of rendered metric depth against ground truth (the example scene has it)."""
    import numpy as np

    from ..nerf.render import render_view

    errs = []
    for i, name in enumerate(views.names):
        gt = np.load(depth_dir / (Path(name).stem + ".npy"))
        d = render_view(t.field, t.sampler, t.cfg.render, views.cameras[i], views.c2w[i])["depth"].numpy()
        errs.append(np.abs(d - gt) / gt)
    return float(np.median(np.concatenate([e.ravel() for e in errs])))


def run_one(name: str, scene: Path, minutes: list[float], n_views: int, cfg: TrainConfig,
            depth_dir: Path | None = None, sweep: bool = True) -> dict:
    views = load_views(scene, "test", cfg.max_side, n_views)
    trainer = Trainer(scene, cfg)
    lpips = lpips_or_none(trainer.dev)
    evals = []

    def at(seconds, t: Trainer):
        t0 = time.perf_counter()
        t.bake_render_grid()  # the model as it would be saved now
        r = evaluate_views(t.field, t.sampler, t.cfg.render, views, lpips=lpips)
        coarse = evaluate_views(t.field, t.grid, t.cfg.render, views)
        r["training_grid"] = {k: coarse[k] for k in ("psnr", "samples_per_ray", "ms_per_frame")}
        if depth_dir is not None:
            r["depth_median_relative_error"] = depth_error(t, views, depth_dir)
        t.field.train()
        evals.append({"train_seconds": seconds, "step": t.step, **r})
        print(f"  {name} after {seconds / 60:g} min ({t.step} steps): PSNR {r['psnr']:.2f} dB, SSIM {r['ssim']:.4f}, "
              f"LPIPS {r['lpips'] if r['lpips'] is None else round(r['lpips'], 4)}, "
              f"{r['ms_per_frame']:.0f} ms/frame ({time.perf_counter() - t0:.0f}s to evaluate)", flush=True)

    cfg.max_seconds = max(minutes) * 60
    res = trainer.run(on_progress=lambda s: None, milestones=[m * 60 for m in minutes], on_milestone=at)
    k = views.cameras[0]
    return {"dataset": name, "width": k.w, "height": k.h, "test_views": len(views),
            "steps": res.steps, "train_seconds": res.train_seconds, "steps_per_second": res.steps / res.train_seconds,
            "samples_per_ray_train": res.samples_per_ray, "evals": evals, "val_curve": res.curve,
            "render": render_sweep(trainer, views, min(n_views, 5)) if sweep else []}


def plot(results: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.5))
    for r in results["runs"]:
        xs = [e["train_seconds"] / 60 for e in r["evals"]]
        a.plot(xs, [e["psnr"] for e in r["evals"]], "o-", label=f"{r['dataset']} {r['width']}x{r['height']}")
        for grid in (True, False):
            rows = [x for x in r["render"] if x["occupancy_grid"] == grid]
            if not rows:  # --no-sweep
                continue
            b.plot([x["samples_per_ray"] for x in rows], [x["ms_per_frame"] for x in rows], "o-" if grid else "x--",
                   label=f"{r['dataset']} {'grid' if grid else 'no grid'}")
            for x in rows:
                b.annotate(f"{x['psnr']:.1f} dB", (x["samples_per_ray"], x["ms_per_frame"]), fontsize=7)
    a.set(xlabel="training minutes", ylabel="test PSNR (dB)", title="time to PSNR")
    a.axhline(30, color="grey", lw=0.5, ls=":")
    a.legend(fontsize=8)
    if any(r["render"] for r in results["runs"]):
        b.set(xlabel="samples per ray", ylabel="ms per frame", xscale="log", yscale="log",
              title="render time against samples per ray (labels: PSNR)")
        b.legend(fontsize=7)
    machine.save_figure(fig, results, path)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--out", default="bench-out/nerf")
    p.add_argument("--datasets", default="lego200,lego400,example")
    p.add_argument("--minutes", default="1,2,5,10", help="evaluate after these training minutes")
    p.add_argument("--views", type=int, default=25, help="first N test views")
    p.add_argument("--march-steps", type=int, default=512)
    p.add_argument("--no-sweep", action="store_true", help="skip the render-time sweep (slow on large scenes)")
    p.add_argument("--max-side", type=int, default=800, help="real sets: longest photo side in the artifact")
    a = p.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    minutes = [float(m) for m in a.minutes.split(",")]
    results = {"machine": machine.describe(), "minutes": minutes, "runs": []}
    for name in a.datasets.split(","):
        scene = prepare(name, out / "scenes", a.max_side)
        if scene is None:
            continue
        print(f"{name}: training {max(minutes):g} min", flush=True)
        torch.manual_seed(0)
        cfg = TrainConfig(render=RenderConfig(n_steps=a.march_steps), val_every=1e9)
        depth_dir = out / "scenes" / "example-photos" / "depth" if name == "example" else None
        results["runs"].append(run_one(name, scene, minutes, a.views, cfg, depth_dir, not a.no_sweep))
        results["peak_rss_mb"] = machine.peak_rss_mb()
        (out / "results.json").write_text(json.dumps(results, indent=1))
        plot(results, out / "nerf.png")
    print(f"wrote {out / 'results.json'} and {out / 'nerf.png'} (peak RSS {machine.peak_rss_mb():.0f} MB)")


if __name__ == "__main__":
    main()
