"""`make bench-compose`: the cost of compositing glTF assets into the NeRF, and its accuracy.

On the built-in room (trained briefly if it has no model yet), with the built-in cube
on the table and the sample glTF models beside it when ../shared/datasets/gltf exists:
for square per-eye frames of 640 and 1300 pixels, ms for the GL pass, for the NeRF
alone, for the transmittance composite and for the depth-test composite, with the
samples each evaluated; and, against the room's true depth, the fraction of asset
pixels showing the wrong occluder in each mode. Writes bench-out/compose/results.json
and compose.png.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from ..artifact import read_transforms
from ..assets.placement import Placement
from ..assets.write import example_asset
from ..camera import Intrinsics
from ..compose import HybridScene, wrong_occluder_fraction
from ..example import render_views
from ..nerf.train import TrainConfig, Trainer
from . import machine
from .nerf import DATASETS, prepare


def placements(folder: Path) -> list[Placement]:
    cube = example_asset(folder / "cube.glb").resolve()
    out = [Placement("cube", str(cube), (0.05, 0.74, 0.05), (0.0, 0.2588, 0.0, 0.9659), 0.5)]
    gltf = DATASETS / "gltf"
    if gltf.exists():  # third-party samples, read in place
        out += [Placement("duck", str(gltf / "Duck.glb"), (-0.9, 0.0, 0.9), scale=0.25),
                Placement("boxtextured", str(gltf / "BoxTextured.glb"), (1.3, 0.25, -0.5), scale=0.5),
                Placement("avocado", str(gltf / "Avocado.glb"), (-0.3, 0.77, -0.1), scale=4.0)]
    return out


def square(k: Intrinsics, side: int) -> Intrinsics:
    """A headset-like square eye with the scene camera's vertical field of view."""
    fl = k.fl_y * side / k.h
    return Intrinsics(fl, fl, side / 2, side / 2, side, side)


def timed(fn, *args, **kw):
    t0 = time.perf_counter()
    out = fn(*args, **kw)
    return out, (time.perf_counter() - t0) * 1e3


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--out", default="bench-out/compose")
    p.add_argument("--sizes", default="640,1300")
    p.add_argument("--views", type=int, default=1, help="test views per size (a 1300x1300 NeRF frame takes ~1 min)")
    p.add_argument("--train-seconds", type=float, default=120.0, help="training budget when the scene has no model")
    a = p.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    scene = prepare("example", out / "scenes")
    if not (scene / "model.pt").exists():
        print(f"training the room for {a.train_seconds:g} s", flush=True)
        t = Trainer(scene, TrainConfig(max_seconds=a.train_seconds, val_every=1e9))
        t.run(on_progress=lambda s: None)
        t.save()
    hybrid = HybridScene(scene, placements=placements(out))
    bare = HybridScene(scene, placements=[])
    poses = read_transforms(scene / "transforms.json")
    cams = [f.c2w for f in poses.split("test")][: a.views]
    rows = []
    for side in (int(s) for s in a.sizes.split(",")):
        k = square(poses.intrinsics, side)
        _, true_depth = render_views(cams, k, supersample=1)
        for i, c2w in enumerate(cams):
            hybrid.draw_assets(k, c2w)  # warm: context, uploads and targets of this size exist from here on
            gl_ms = float(np.median([timed(hybrid.draw_assets, k, c2w)[1] for _ in range(5)]))
            nerf, nerf_ms = timed(bare.render, k, c2w)
            trans, trans_ms = timed(hybrid.render, k, c2w, mode="transmittance")
            hard, hard_ms = timed(hybrid.render, k, c2w, mode="depth-test")
            covered = int(np.isfinite(trans["asset_depth"].numpy()).sum())
            row = {"size": side, "view": i, "asset_pixels": covered, "gl_ms": gl_ms,
                   "nerf_alone_ms": nerf_ms, "transmittance_ms": trans_ms, "depth_test_ms": hard_ms,
                   "samples_nerf_alone": nerf["samples"], "samples_transmittance": trans["samples"],
                   "samples_depth_test": hard["samples"],
                   "samples_saved": 1 - trans["samples"] / max(nerf["samples"], 1),
                   "wrong_occluder_transmittance": wrong_occluder_fraction(trans, true_depth[i]),
                   "wrong_occluder_depth_test": wrong_occluder_fraction(hard, true_depth[i])}
            rows.append(row)
            print(f"  {side}x{side} view {i}: GL {row['gl_ms']:.0f} ms, NeRF alone {nerf_ms:.0f} ms, "
                  f"transmittance {trans_ms:.0f} ms ({100 * row['samples_saved']:.1f}% fewer samples), "
                  f"depth test {hard_ms:.0f} ms; wrong occluder {row['wrong_occluder_transmittance']:.3f} "
                  f"vs {row['wrong_occluder_depth_test']:.3f} over {covered} asset pixels", flush=True)
            if i == 0:
                from PIL import Image

                for name, f in (("transmittance", trans), ("depth-test", hard), ("nerf", nerf)):
                    Image.fromarray((f["rgb"].numpy() * 255 + 0.5).astype(np.uint8)).save(
                        out / f"{side}-{name}.png")
    results = {"machine": machine.describe(), "assets": sorted(hybrid.assets), "asset_errors": hybrid.errors,
               "rows": rows, "peak_rss_mb": machine.peak_rss_mb()}
    (out / "results.json").write_text(json.dumps(results, indent=1))
    plot(results, out / "compose.png")
    print(f"wrote {out / 'results.json'} and {out / 'compose.png'}")


def plot(results: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = results["rows"]
    sizes = sorted({r["size"] for r in rows})
    keys = [("gl_ms", "GL pass"), ("nerf_alone_ms", "NeRF alone"), ("transmittance_ms", "transmittance"),
            ("depth_test_ms", "depth test")]
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.5))
    x = np.arange(len(sizes))
    for j, (key, label) in enumerate(keys):
        a.bar(x + (j - 1.5) * 0.2, [np.mean([r[key] for r in rows if r["size"] == s]) for s in sizes], 0.2,
              label=label)
    a.set(xticks=x, xticklabels=[f"{s}x{s}" for s in sizes], ylabel="ms per frame", yscale="log",
          title="frame time (mean over views)")
    a.legend(fontsize=8)
    for mode, marker in (("transmittance", "o"), ("depth_test", "x")):
        b.plot([r[f"{mode}_ms"] for r in rows], [r[f"wrong_occluder_{mode}"] for r in rows], marker, label=mode)
    b.set(xlabel="ms per frame", ylabel="fraction of asset pixels with the wrong occluder", xscale="log",
          title="composite error against time")
    b.legend(fontsize=8)
    machine.save_figure(fig, results, path)


if __name__ == "__main__":
    torch.manual_seed(0)
    main()
