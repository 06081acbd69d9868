"""Rendering an exported field (field.onnx + field.npz) with onnxruntime and numpy: no torch.

The same marching and compositing as render.py's round-based path, in numpy: rays are
marched through the occupancy grid a few occupied samples at a time and dropped once
opaque, the field is evaluated by one onnxruntime call per round.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..camera import Intrinsics, Tile, tile_rays
from . import space

WINDOW = 256  # steps marched per ray per round at most


class OrtField:
    def __init__(self, scene: Path, providers: list[str] | None = None):
        import onnxruntime as ort

        scene = Path(scene)
        opts = ort.SessionOptions()
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        self.session = ort.InferenceSession(str(scene / "field.onnx"), opts,
                                            providers=providers or ort.get_available_providers())
        meta = np.load(scene / "field.npz")
        self.aabb = meta["aabb"].astype(np.float32)
        self.occupied = meta["occupied"]
        self.res = round(self.occupied.size ** (1 / 3))
        self.cfg = json.loads(str(meta["render_config"]))
        self.contract = bool(meta["contract"]) if "contract" in meta else False  # exported before contraction
        self.grow = space.grows(self.contract)

    def __call__(self, x: np.ndarray, d: np.ndarray):
        sigma, rgb = self.session.run(None, {"x": x.astype(np.float32), "d": d.astype(np.float32)})
        return sigma, rgb


def _march(f: OrtField, o, d, near, far, step, k0, quota):
    """First `quota` occupied steps from k0 per ray -> ray index, step k, next step (numpy)."""
    k_past = np.ceil(space.s_at((far - near).astype(np.float64), step, f.grow) - 0.5).astype(np.int64)
    # A window of steps per round: a contracted ray has ~1300, and [rays, steps, 3] arrays of them all would
    # take gigabytes per chunk. Rays that take no quota resume at the window's end.
    n_steps = min(int(max((k_past - k0).max(), 0)) + 1, WINDOW)
    k = k0[:, None] + np.arange(n_steps)[None, :]
    t = near[:, None] + space.tau_at(k + 0.5, step, f.grow).astype(np.float32)
    x = o[:, None, :] + d[:, None, :] * t[..., None]
    u = space.to_unit(x, f.aabb, f.contract)
    c = np.clip((u * f.res).astype(np.int64), 0, f.res - 1)
    keep = (t < far[:, None]) & ((u >= 0) & (u <= 1)).all(-1)
    keep &= f.occupied[(c[..., 0] * f.res + c[..., 1]) * f.res + c[..., 2]]
    keep &= np.cumsum(keep, 1) <= quota
    ray, col = np.nonzero(keep)
    full = keep.sum(1) >= quota
    last = np.where(keep, np.arange(n_steps)[None, :], -1).max(1)
    k_next = np.where(full, k0 + last + 1, k0 + n_steps)
    return ray, k[ray, col], k_next


def render_rays(f: OrtField, o, d, bg, chunk: int = 1 << 13):
    cfg = f.cfg
    step = float(np.linalg.norm(f.aabb[1] - f.aabb[0])) / cfg["n_steps"]
    rgb, opac, dep = [], [], []
    for s in range(0, len(o), chunk):
        oc, dc = o[s : s + chunk], d[s : s + chunk]
        n = len(oc)
        near, far = space.ray_bounds(oc, dc, f.aabb, cfg["near"], f.contract)
        trans, col, t_sum = np.ones(n, np.float32), np.zeros((n, 3), np.float32), np.zeros(n, np.float32)
        k0 = np.zeros(n, np.int64)
        alive = np.nonzero(far > near)[0]
        while alive.size:
            ray, k, k_next = _march(f, oc[alive], dc[alive], near[alive], far[alive], step, k0[alive],
                                    cfg["round_samples"])
            if ray.size:
                ga = alive[ray]
                t0 = np.maximum(near[ga] + space.tau_at(k.astype(np.float64), step, f.grow), near[ga])
                t1 = np.minimum(near[ga] + space.tau_at(k + 1.0, step, f.grow), far[ga])
                t = (near[ga] + space.tau_at(k + 0.5, step, f.grow)).astype(np.float32)
                sigma, c = f(oc[ga] + dc[ga] * t[:, None], dc[ga])
                tau = np.clip(sigma * (t1 - t0), 0, 30).astype(np.float64)
                # exclusive cumsum of tau within each ray of this round
                cs = np.cumsum(tau)
                first = np.r_[True, ray[1:] != ray[:-1]]
                base = (cs - tau)[first][np.cumsum(first) - 1]
                tr = np.exp(-(cs - tau - base))
                w = (trans[ga] * tr * (1 - np.exp(-tau))).astype(np.float32)
                for j in range(3):
                    col[:, j] += np.bincount(ga, w * c[:, j], n)
                t_sum += np.bincount(ga, w * t, n)
                trans *= np.exp(-np.bincount(ga, tau, n)).astype(np.float32)
            k0[alive] = k_next
            t_next = near[alive] + space.tau_at(k_next + 0.5, step, f.grow)
            alive = alive[(t_next < far[alive]) & (trans[alive] > cfg["min_transmittance"])]
        a = 1 - trans
        rgb.append(col + trans[:, None] * bg)
        opac.append(a)
        dep.append(np.clip(t_sum / np.maximum(a, 1e-6), near, np.maximum(far, near)))
    return np.concatenate(rgb), np.concatenate(opac), np.concatenate(dep)


def render_view(f: OrtField, k: Intrinsics, c2w: np.ndarray, white_bg: bool = False, tile: Tile | None = None):
    """rgb [h, w, 3] float, depth [h, w] along the camera axis, opacity [h, w] (scene units)."""
    t = tile or Tile.full(k)
    o, d, axis = (a.astype(np.float32) for a in tile_rays(k, np.asarray(c2w, np.float64), tile))
    bg = np.full(3, 1.0 if white_bg else 0.0, np.float32)
    rgb, opac, dep = render_rays(f, o, d, bg)
    return {"rgb": np.clip(rgb, 0, 1).reshape(t.h, t.w, 3), "depth": (dep * axis).reshape(t.h, t.w),
            "opacity": opac.reshape(t.h, t.w)}
