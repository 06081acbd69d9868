"""`make bench-gpu`: the fused Triton kernels (renderer/nerf/triton_kernels.py) against the torch path.

On a GPU: ms per 1300x1300 eye for lego and the room (both eyes in one launch, so a stereo frame is one call),
samples per second, and training steps per second with the Triton hash encoding against the torch reference, in
the same run. On a machine without one, what can be said honestly: each trained scene's samples per ray (measured
on this CPU at a smaller size), the kernels' arithmetic per sample (bytes gathered, FLOPs), the H100 time that
arithmetic implies at its memory bandwidth and its FP32 rate, and the interpreter's agreement with the torch
reference on the trained fields' own rays. Writes bench-out/gpu/results.json and gpu.png.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from ..camera import Intrinsics, Tile, tile_rays
from ..nerf import checkpoint, space, triton_kernels
from ..nerf.render import RenderConfig, _render_chunk, ray_bounds, render_infer, step_size
from . import machine
from .render_less import lego
from .reproject import trained_room

EYE = 1300  # the paper's per-eye side
# An H100 SXM's published peaks: HBM3 bandwidth and non-tensor FP32 (the kernel's tl.dot is ieee fp32).
H100 = {"bytes_per_s": 3.35e12, "fp32_flops": 67e12}


def arithmetic(field) -> dict:
    """Per sample of the fused kernel: bytes gathered from the hash table, and FLOPs (2 per multiply-add)."""
    c = field.cfg
    gathers = c.levels * 8 * c.features * 4  # fp32 corner features, the only per-sample memory traffic
    layers = [m for m in (*field.density_mlp, *field.colour_mlp) if isinstance(m, torch.nn.Linear)]
    mlp = sum(2 * m.in_features * m.out_features for m in layers)
    encoding = c.levels * 8 * (c.features * 2 + 12)  # weight products, hash, blend
    return {"bytes_per_sample": gathers, "flops_per_sample": mlp + encoding + 60}  # + SH and compositing


def implied_ms(samples: float, per: dict) -> dict:
    mem = samples * per["bytes_per_sample"] / H100["bytes_per_s"] * 1e3
    flop = samples * per["flops_per_sample"] / H100["fp32_flops"] * 1e3
    return {"memory_bound_ms": mem, "fp32_bound_ms": flop, "lower_bound_ms": max(mem, flop)}


def eye_rays(scene: Path, side: int, dev) -> tuple:
    """Rays of a square side x side eye from the scene's first held-out view (its pose, its focal length
    scaled: the view a photo of the set shows, not the open sky a start spot may face)."""
    from ..nerf.data import load_views

    views = load_views(scene, "test", None, 1)
    k0 = views.cameras[0]
    f = k0.fl_x * side / k0.w
    k = Intrinsics(f, f, side / 2, side / 2, side, side)
    o, d, _ = tile_rays(k, views.c2w[0].to(dev), Tile.full(k))
    return o, d


def timed(fn, dev, repeats: int) -> tuple[float, object]:
    out = fn()  # warm-up: Triton compiles on first launch
    times = []
    for _ in range(repeats):
        if dev.type == "cuda":
            torch.cuda.synchronize()
        t0 = time.perf_counter()
        out = fn()
        if dev.type == "cuda":
            torch.cuda.synchronize()
        times.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(times)), out


@torch.no_grad()
def on_gpu(name: str, scene: Path, repeats: int) -> dict:
    dev = torch.device("cuda")
    field, grid, rcfg, _ = checkpoint.load(scene / "model.pt", device=dev)
    o, d = eye_rays(scene, EYE, dev)
    o2, d2 = torch.cat([o, o]), torch.cat([d, d])  # both eyes in one launch
    bg = torch.zeros(1, 3, device=dev)
    row = {"scene": name}
    for path in ("triton", "torch"):
        cfg = RenderConfig(**{**vars(rcfg), "triton": path == "triton"})
        ms, out = timed(lambda cfg=cfg: render_infer(field, grid, o2, d2, cfg, bg), dev, repeats)
        row[path] = {"ms_per_eye": ms / 2, "samples_per_ray": out.n_samples / o2.shape[0],
                     "samples_per_s": out.n_samples / (ms / 1e3)}
        print(f"{name} {path}: {ms / 2:.1f} ms per {EYE}² eye (stereo in one launch), "
              f"{row[path]['samples_per_ray']:.1f} samples/ray, {row[path]['samples_per_s'] / 1e9:.2f} G samples/s",
              flush=True)
    row["arithmetic"] = arithmetic(field)
    return row


def training_steps(scene: Path, steps: int) -> dict:
    from contextlib import nullcontext

    from ..nerf import kernels
    from ..nerf.train import TrainConfig, Trainer

    row = {}
    for path in ("triton", "torch"):
        with kernels.disabled() if path == "torch" else nullcontext():  # disabled(): plain torch, no Triton
            t = Trainer(scene, TrainConfig(max_steps=steps, val_every=1e9, device="cuda"))
            t0 = time.perf_counter()
            t.run(on_progress=lambda s: None)
            torch.cuda.synchronize()
            row[path] = {"steps_per_s": steps / (time.perf_counter() - t0)}
        print(f"training {path} hash encoding: {row[path]['steps_per_s']:.1f} steps/s", flush=True)
    return row


@torch.no_grad()
def on_cpu(name: str, scene: Path, side: int) -> dict:
    """No GPU: samples per ray from this CPU's fused kernel, the arithmetic and the H100 time it implies, and the
    Triton kernels in the interpreter against the torch reference on a few hundred of the field's own rays."""
    field, grid, rcfg, _ = checkpoint.load(scene / "model.pt")
    o, d = eye_rays(scene, side, torch.device("cpu"))
    t0 = time.perf_counter()
    out = render_infer(field, grid, o, d, rcfg, torch.zeros(1, 3))
    cpu_ms = (time.perf_counter() - t0) * 1e3
    spr = out.n_samples / o.shape[0]
    per = arithmetic(field)
    row = {"scene": name, "samples_per_ray": spr, "arithmetic": per, "cpu_fused": {
        "side": side, "ms": cpu_ms, "ms_per_1300_eye_scaled": cpu_ms * (EYE / side) ** 2}}
    row["h100_implied"] = implied_ms(EYE * EYE * spr, per)
    pick = torch.randperm(o.shape[0], generator=torch.Generator().manual_seed(0))[:256]
    if triton_kernels.available(o) and triton_kernels.supported(field):
        near, far = ray_bounds(field, o[pick], d[pick], rcfg)
        ref = _render_chunk(field, grid, o[pick], d[pick], near, far, rcfg, torch.zeros(1, 3))
        t0 = time.perf_counter()
        rgb, opacity, depth, samples = triton_kernels.render_rays(
            field, grid.occupied, o[pick], d[pick], near, far, step_size(field.aabb, rcfg),
            space.grows(field.cfg.contract), rcfg.min_transmittance)
        row["interpreter"] = {"rays": 256, "s": time.perf_counter() - t0,
                              "rgb_max_err": float((rgb - ref.rgb).abs().max()),
                              "opacity_max_err": float((opacity - ref.opacity).abs().max()),
                              "samples_equal": int(samples.sum()) == ref.n_samples}
    imp = row["h100_implied"]
    print(f"{name}: {spr:.1f} samples/ray; {per['bytes_per_sample']} B and {per['flops_per_sample'] / 1e3:.1f} kFLOP "
          f"per sample; a {EYE}² eye is {EYE * EYE * spr / 1e6:.1f} M samples: on an H100 at least "
          f"{imp['lower_bound_ms']:.1f} ms ({imp['memory_bound_ms']:.1f} ms at HBM bandwidth, "
          f"{imp['fp32_bound_ms']:.1f} ms at FP32 peak); this CPU's fused kernel: {cpu_ms:.0f} ms at {side}², "
          f"{row['cpu_fused']['ms_per_1300_eye_scaled'] / 1e3:.1f} s per {EYE}² eye scaled", flush=True)
    if "interpreter" in row:
        i = row["interpreter"]
        print(f"{name}: Triton interpreter against torch on 256 of its rays: rgb {i['rgb_max_err']:.1e}, "
              f"opacity {i['opacity_max_err']:.1e}, same samples: {i['samples_equal']}", flush=True)
    return row


def plot(results: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = results["rows"]
    fig, ax = plt.subplots(figsize=(7, 4))
    names = [r["scene"] for r in rows]
    if results["gpu"]:
        bars = {"triton": [r["triton"]["ms_per_eye"] for r in rows], "torch": [r["torch"]["ms_per_eye"] for r in rows]}
        title = f"ms per {EYE}² eye, measured"
    else:
        bars = {"H100 memory bound": [r["h100_implied"]["memory_bound_ms"] for r in rows],
                "H100 FP32 bound": [r["h100_implied"]["fp32_bound_ms"] for r in rows]}
        title = f"ms per {EYE}² eye implied by the arithmetic (no GPU here)"
    x = np.arange(len(rows))
    for j, (label, v) in enumerate(bars.items()):
        ax.bar(x + 0.4 * j, v, 0.4, label=label)
    ax.axhline(25, color="grey", ls=":", lw=0.8, label="goal: 25 ms")
    ax.set(xticks=x + 0.2, xticklabels=names, ylabel="ms", title=title)
    ax.legend(fontsize=8)
    machine.save_figure(fig, results, path)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default="bench-out/gpu")
    ap.add_argument("--scenes", default="lego,room")
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--cpu-side", type=int, default=128, help="without a GPU: the side the CPU renders at")
    ap.add_argument("--train-steps", type=int, default=300, help="with a GPU: steps timed per hash path")
    ap.add_argument("--models", default="bench-out/render-less",
                    help="where the trained scenes are kept (shared with bench-render-less; trained if missing)")
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    gpu = torch.cuda.is_available() and triton_kernels.triton is not None
    if not gpu:
        print("no GPU here: samples per ray, the kernels' arithmetic and the H100 time it implies", flush=True)
    results = {"machine": machine.describe(), "gpu": gpu, "h100": H100, "rows": []}
    for name in a.scenes.split(","):
        models = Path(a.models)
        scene = trained_room(models, 120.0) if name == "room" else lego(models, 2000)
        if scene is None:
            continue
        row = on_gpu(name, scene, a.repeats) if gpu else on_cpu(name, scene, a.cpu_side)
        if gpu:
            row["training"] = training_steps(scene, a.train_steps)
        results["rows"].append(row)
        (out / "results.json").write_text(json.dumps(results, indent=1))
    plot(results, out / "gpu.png")
    print(f"wrote {out / 'results.json'} and {out / 'gpu.png'}")


if __name__ == "__main__":
    main()
