"""`make bench-render-less`: rays per frame, time per frame and error, for foveation and frame-to-frame reuse.

One renderer's frames along bench-reproject's head path (20 s of walking and looking around), at `--hz` frames a
second for that renderer (its history is one of its own frames old: with N renderers in "frames" mode each sees
every N-th frame, so 5 Hz is a 10 fps session on 2 renderers). Each frame is rendered four ways: today's (every
pixel a ray: the reference), foveated (encoder/resolution.py's level), reusing the renderer's last frame, and
both. For each: rays rendered, milliseconds (the planner's own work included), and PSNR against the full render
from the same pose, over the inset and over the whole image. One eye: the other is the same computation with its
own history, so a stereo frame costs twice what is given per eye. `--before cubic=0` adds the two reusing
variants again with those ReuseConfig fields changed (here: bilinear resampling), side by side in one run.
Writes bench-out/render-less/results.json and render-less.png.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from ...encoder.resolution import LEVELS
from ..camera import Intrinsics, Tile
from ..compose import HybridScene
from ..daemon import scene_pose, start_view
from ..foveation import Fovea, inset_mask
from ..planner import Planner
from ..reuse import ReuseConfig
from . import machine
from .nerf import prepare
from .reproject import head_path, room

VARIANTS = ("full", "foveated", "reuse", "reuse+foveated")
BEFORE = " (before)"


def lego(out: Path, steps: int) -> Path | None:
    from ..nerf.train import TrainConfig, Trainer

    scene = prepare("lego200", out / "scenes")
    if scene is not None and not (scene / "model.pt").exists():
        print(f"training lego for {steps} steps", flush=True)
        t = Trainer(scene, TrainConfig(max_steps=steps, val_every=1e9))
        t.run(on_progress=lambda s: None)
        t.save()
    return scene


def psnr(a: torch.Tensor, b: torch.Tensor, mask: torch.Tensor | None = None) -> float:
    d = (a - b) ** 2
    mse = float(d[mask].mean() if mask is not None else d.mean())
    return 99.0 if mse <= 1e-10 else -10 * np.log10(mse)


@torch.no_grad()
def run_scene(name: str, scene: Path, a) -> dict:
    hybrid = HybridScene(scene, placements=[])
    k = Intrinsics(a.side / 2, a.side / 2, a.side / 2, a.side / 2, a.side, a.side)  # 90 degrees across
    tile = Tile.full(k)
    radius, stride = LEVELS[a.foveation]
    radius = a.inset if a.inset is not None else radius
    fovea = Fovea(k.cx, k.cy, radius * k.w, stride)
    inset = inset_mask(tile, fovea)
    path = head_path(start_view(scene, hybrid.field), a.seconds, a.hz)
    variants = list(VARIANTS) + [v + BEFORE for v in VARIANTS[1:] if (a.before and v.startswith("reuse")) or
                                 (a.before_linear_fill and "foveated" in v)]
    cfgs = {v: ReuseConfig.parse(",".join([a.reuse] + ([a.before] if v.endswith(BEFORE) else []))).in_scene_units(
        hybrid.manifest.metres_to_scene) for v in variants}
    planners = {v: Planner(cfgs[v] if v.startswith("reuse") else None,
                           cubic_fill=not (a.before_linear_fill and v.endswith(BEFORE))) for v in variants}
    full_fovea = Fovea(k.cx, k.cy, 0.0, 1.0)
    rows = []
    for i, c2w_xr in enumerate(path):
        c2w = scene_pose(c2w_xr, hybrid.manifest.scene_from_xr)
        row, ref = {"frame": i}, None
        for v in variants:
            t0 = time.perf_counter()
            out = planners[v].frame(0, k, tile, c2w, fovea if "foveated" in v else full_fovea,
                                    lambda idx, c2w=c2w: hybrid.composite(k, c2w, None, tile, idx))
            ms = (time.perf_counter() - t0) * 1e3
            ref = out.rgb if ref is None else ref
            row[v] = {"rays": out.rays, "ms": round(ms, 1), "psnr": round(psnr(out.rgb, ref), 2),
                      "psnr_inset": round(psnr(out.rgb, ref, inset), 2), "reused": out.reused}
        rows.append(row)
        if i % 10 == 0:
            print(f"{name} frame {i}/{len(path)}: " + ", ".join(
                f"{v} {row[v]['rays']} rays {row[v]['ms']:.0f} ms {row[v]['psnr']:.1f} dB" for v in variants),
                flush=True)
    summary = {}
    for v in variants:
        rays = np.array([r[v]["rays"] for r in rows], float)
        summary[v] = {"rays_per_frame": float(rays.mean()), "ms_per_eye": float(np.median([r[v]["ms"] for r in rows])),
                      "ms_per_stereo_frame": 2 * float(np.median([r[v]["ms"] for r in rows])),
                      "psnr_mean": float(np.mean([r[v]["psnr"] for r in rows])),
                      "psnr_p5": float(np.percentile([r[v]["psnr"] for r in rows], 5)),
                      "psnr_inset_mean": float(np.mean([r[v]["psnr_inset"] for r in rows]))}
    full = summary["full"]["rays_per_frame"]
    for v in variants:
        summary[v]["fewer_rays"] = full / max(summary[v]["rays_per_frame"], 1.0)
        print(f"{name} {v:24s}: {summary[v]['rays_per_frame']:8.0f} rays/frame "
              f"({summary[v]['fewer_rays']:.1f}x fewer), "
              f"{summary[v]['ms_per_stereo_frame']:6.0f} ms/stereo frame, PSNR {summary[v]['psnr_mean']:.2f} dB "
              f"(5th percentile {summary[v]['psnr_p5']:.2f}, inset {summary[v]['psnr_inset_mean']:.2f})", flush=True)
    return {"scene": name, "side": a.side, "hz": a.hz, "foveation": a.foveation, "inset": radius, "stride": stride,
            "reuse": vars(ReuseConfig.parse(a.reuse)), "before": a.before, "before_linear_fill": a.before_linear_fill,
            "room_steps": a.room_steps, "train_seconds": a.train_seconds, "summary": summary, "frames": rows}


def plot(results: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = results["runs"]
    fig, axes = plt.subplots(2, len(runs), figsize=(6.5 * len(runs), 8), squeeze=False)
    for j, run in enumerate(runs):
        a, b = axes[0][j], axes[1][j]
        for v in run["summary"]:
            s = run["summary"][v]
            y = s["psnr_p5"] if v != "full" else 60  # the 5th percentile: frames of open sky are exact
            a.scatter(s["rays_per_frame"], y, label=v)
            a.annotate(f"{s['ms_per_stereo_frame']:.0f} ms", (s["rays_per_frame"], y), fontsize=7)
            b.plot([r[v]["rays"] for r in run["frames"]], label=v, lw=0.8)
        a.axhline(35, color="grey", lw=0.5, ls=":")
        a.set(xscale="log", xlabel="rays per frame (one eye)", ylabel="PSNR vs the full render, 5th pct (dB; full: 60)",
              title=f"{run['scene']} {run['side']}² at {run['hz']:g} Hz, foveation {run['foveation']}\n(inset "
                    f"{run.get('inset', 0):.2f}, stride {run.get('stride', 0):g}; labels: ms per stereo frame)")
        b.set(yscale="log", xlabel="frame", ylabel="rays rendered", title="rays per frame along the head path")
        a.legend(fontsize=7)
        b.legend(fontsize=7)
    machine.save_figure(fig, results, path)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default="bench-out/render-less")
    ap.add_argument("--scenes", default="room,lego")
    ap.add_argument("--side", type=int, default=256, help="square eye, pixels (90 degrees across)")
    ap.add_argument("--hz", type=float, default=5.0, help="frames per second one renderer draws")
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--foveation", default="high", choices=[n for n in LEVELS if n != "off"])
    ap.add_argument("--inset", type=float, help="the level's inset radius instead, as a fraction of the width")
    ap.add_argument("--room-steps", type=int, default=1500,
                    help="the room's training budget, untrained (steps, not seconds: the same model on any machine)")
    ap.add_argument("--train-seconds", type=float, help="a time budget for the room instead (as before: 120)")
    ap.add_argument("--lego-steps", type=int, default=2000)
    ap.add_argument("--reuse", default="", metavar="K=V,...", help="ReuseConfig fields to change (tolerance=0.1)")
    ap.add_argument("--before", default="", metavar="K=V,...", help="also run the reusing variants so (cubic=0)")
    ap.add_argument("--before-linear-fill", action="store_true",
                    help="also run the foveated variants with the surround's colour filled linearly, as before (and "
                         "--before's variants so, if given)")
    a = ap.parse_args(argv)
    for spec in (a.reuse, a.before):
        try:
            ReuseConfig.parse(spec)
        except ValueError as e:
            ap.error(str(e))
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    results = {"machine": machine.describe(), "runs": []}
    for name in a.scenes.split(","):
        scene = room(out, a) if name == "room" else lego(out, a.lego_steps)
        if scene is None:
            continue
        results["runs"].append(run_scene(name, scene, a))
        (out / "results.json").write_text(json.dumps(results, indent=1))
        plot(results, out / "render-less.png")
    print(f"wrote {out / 'results.json'} and {out / 'render-less.png'}")


if __name__ == "__main__":
    main()
