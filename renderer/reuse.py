"""Frame-to-frame reuse: the last frame a renderer drew for an eye's tile, reprojected to the new pose, supplies
every pixel it can vouch for, and only the rest is rendered.

Nearly every pixel of a frame was rendered a moment ago from almost the same pose. For the new pose:

1. The old frame's pixels with a depth are splatted into the new view (2x2 footprint, nearest wins): each new
   pixel's depth estimate.
2. Each new pixel is taken back to the old frame at that depth. It is reused when its four bilinear neighbours
   there are all reusable (a real ray's result, a surface or empty, no asset in it) and the depth it arrives at
   agrees, within `tolerance` (relative), with the surface between them (interpolated in inverse depth, which is
   linear across a plane's image: a slanted floor agrees); a neighbour beside a depth edge must agree on its
   own. An edge, a surface seen at a new angle past the tolerance or a disocclusion fails. A pixel where nothing
   landed is reused only as empty space, when its ray points into empty old pixels (the sky behind lego).
   Its colour is resampled with a Catmull-Rom cubic clamped to those neighbours' range (resample), so a pixel
   reused frame after frame stays sharp.
3. Only what nothing could hide in front of is vouched for: the new ray, from `min_depth` to the surface, must
   have been seen empty by the old frame (every stretch of it inside the old view and in front of the old
   surfaces around where it lands; seen_empty). So nothing out of the old view, behind an old surface, or on a
   face the old view saw edge-on (a box's side that a step sideways turns into view) stands unseen in front of
   a reused pixel. What the test cannot know is a thing nearer than `min_depth` that the old view never saw,
   or one thinner than a pixel; the rolling refresh bounds their life.
4. A rolling refresh renders 1/`refresh` of the pixels each frame by a fixed pattern, and any pixel whose
   sources are `2 * refresh` frames old, so resampling blur and missed changes do not live on.

A pose that moved or turned more than the limits, a different image or tile, or a scene that changed (the
alignment) renders a full frame. Asset pixels are never reused: an asset may move or animate, so its pixels are
rendered where it is now, and where it was there is no history (its old pixels are not sources).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import torch
from torch import Tensor

from .camera import Intrinsics, Tile, camera_directions
from .nerf import kernels

ON_SAMPLE = 0.9  # bilinear weight of a corner a ray lands on (within 0.05 px of its centre in each axis)


@dataclass
class ReuseConfig:
    tolerance: float = 0.05  # relative depth agreement for a reused pixel (a NeRF's depth is noisy by a few %)
    refresh: int = 16  # 1/refresh of the pixels is rendered every frame; sources older than 2*refresh never reused
    max_move: float = 0.5  # metres of translation beyond which a full frame is rendered
    max_turn_deg: float = 60.0  # rotation beyond which a full frame is rendered. Every pixel is vouched for on its
    # own, so the limits only spare a reprojection that would find little: 30 degrees and 0.25 m (before) made a
    # renderer drawing one frame a second (2 renderers at 2 fps) render nearly every frame in full: 1.3x fewer
    # rays on bench-render-less's head path at --hz 1, against 2.1x with these
    min_depth: float = 0.3  # metres: nothing unseen stands nearer than this to the eye (the frustum test)
    surface: float = 0.5  # a ray at least this opaque is reusable as a surface at its expected depth. A room trained
    # for 2 minutes has a fifth of its rays under 0.5 opaque (fog): at 0.05 they are reused too, 2.2x fewer rays
    # instead of 1.7x, but 1.6 dB worse (their expected depth is a guess; bench-render-less --reuse surface=0.05)
    empty: float = 0.02  # at most this opaque: reusable as empty space (lego's sky); between the two: never
    cubic: bool = True  # resample the colour with a clamped Catmull-Rom cubic (False: bilinear, as before)
    accumulate: bool = True  # keep a foveated surround's interpolated pixels as coarse sources (planner.py);
    # False, as before: only rays are kept

    LIMITS = {"tolerance": (1e-4, 1.0), "refresh": (1, 1024), "max_move": (0.0, 100.0), "max_turn_deg": (0.0, 180.0),
              "min_depth": (0.0, 100.0), "surface": (0.0, 1.0), "empty": (0.0, 1.0), "cubic": (0, 1),
              "accumulate": (0, 1)}

    @classmethod
    def parse(cls, spec: str) -> ReuseConfig:
        """'tolerance=0.1,cubic=0' -> a config with those fields changed; ValueError, said plainly, for a
        field that is not one or a value outside its limits (a CLI value: bounded before it is used)."""
        fields = {}
        for item in filter(None, spec.split(",")):
            name, _, text = item.partition("=")
            if name not in cls.LIMITS:
                raise ValueError(f"{name!r} is not one of {', '.join(cls.LIMITS)}")
            lo, hi = cls.LIMITS[name]
            try:
                value = float(text)
            except ValueError:
                raise ValueError(f"{name}={text!r} is not a number") from None
            if not lo <= value <= hi:
                raise ValueError(f"{name}={text} is outside [{lo:g}, {hi:g}]")
            kind = type(getattr(cls, name))  # the default's: float, int or bool
            if kind is not float and value != int(value):
                raise ValueError(f"{name}={text} is not a whole number")
            fields[name] = kind(int(value)) if kind is not float else value
        return replace(cls(), **fields)

    def in_scene_units(self, metres_to_scene: float) -> ReuseConfig:
        """The same limits for a scene whose unit is not a metre (the poses and depths reuse works in)."""
        return replace(self, max_move=self.max_move * metres_to_scene, min_depth=self.min_depth * metres_to_scene)


@dataclass
class Frame:
    """What is kept of a frame: the pose, colour, axis depth (inf: empty), whether each pixel may be a source,
    the age of each pixel's content in frames, and which pixels are coarse (interpolated from a foveation
    lattice, not a ray's own result: they may be reused in the surround, never as full resolution)."""

    k: Intrinsics
    tile: Tile
    c2w: np.ndarray  # [4, 4] scene units
    rgb: Tensor  # [h, w, 3] float (half, as the planner keeps it)
    depth: Tensor  # [h, w] axis depth, inf where the ray is empty
    reusable: Tensor  # [h, w] bool
    age: Tensor  # [h, w] int
    number: int = 0  # frames of this history so far (the refresh pattern's phase)
    coarse: Tensor | None = None  # [h, w] bool; None: none is


@dataclass
class Warp:
    """The old frame at the new pose: colour and depth where `ok`, each pixel's age, and whether any of its
    sources was coarse."""

    rgb: Tensor
    depth: Tensor
    ok: Tensor
    age: Tensor
    coarse: Tensor


def moved_too_far(old: np.ndarray, new: np.ndarray, cfg: ReuseConfig) -> bool:
    move = float(np.linalg.norm(new[:3, 3] - old[:3, 3]))
    r = old[:3, :3].T @ new[:3, :3]
    turn = np.degrees(np.arccos(np.clip((np.trace(r) - 1) / 2, -1.0, 1.0)))
    return move > cfg.max_move or turn > cfg.max_turn_deg


def _project(k: Intrinsics, tile: Tile, w2c: Tensor, x: Tensor):
    """World points [n, 3] -> tile pixel coordinates (u, v, pixel centres at integers) and axis depth z."""
    c = x @ w2c[:3, :3].T + w2c[:3, 3]
    z = -c[:, 2]
    zs = torch.where(z > 1e-9, z, torch.full_like(z, 1e-9))
    u = k.fl_x * c[:, 0] / zs + k.cx - 0.5 - tile.x
    v = -k.fl_y * c[:, 1] / zs + k.cy - 0.5 - tile.y
    return u, v, z


def _rays(k: Intrinsics, tile: Tile, c2w: Tensor) -> tuple[Tensor, Tensor]:
    """World origin [3] and per-pixel directions with unit axis depth [h*w, 3]."""
    d = torch.from_numpy(camera_directions(k, tile).reshape(-1, 3)).to(c2w)
    return c2w[:3, 3], d @ c2w[:3, :3].T


def splat_depth(old: Frame, k: Intrinsics, tile: Tile, c2w: Tensor) -> Tensor:
    """The nearest old surface landing on each new pixel (2x2 footprint), inf where none.  -> [h*w]"""
    o, d = _rays(old.k, old.tile, torch.from_numpy(old.c2w).to(c2w))
    src = old.reusable.reshape(-1) & torch.isfinite(old.depth.reshape(-1))
    x = o + d[src] * old.depth.reshape(-1)[src, None].to(c2w)
    u, v, z = _project(k, tile, torch.linalg.inv(c2w), x)
    zbuf = torch.full((tile.h * tile.w,), torch.inf, dtype=c2w.dtype)
    front = z > 1e-6
    u0, v0, z = u[front].floor().long(), v[front].floor().long(), z[front]
    for du in (0, 1):
        for dv in (0, 1):
            uu, vv = u0 + du, v0 + dv
            inside = (uu >= 0) & (uu < tile.w) & (vv >= 0) & (vv < tile.h)
            zbuf.scatter_reduce_(0, (vv * tile.w + uu)[inside], z[inside], "amin")
    return zbuf


def _bilinear(img: Tensor, u: Tensor, v: Tensor):
    """Corner indices and weights of bilinear lookups at (u, v) in an [h, w, ...] image (clamped)."""
    h, w = img.shape[:2]
    u0, v0 = u.floor(), v.floor()
    fu, fv = u - u0, v - v0
    u0, v0 = u0.long().clamp(0, w - 1), v0.long().clamp(0, h - 1)
    u1, v1 = (u0 + 1).clamp(max=w - 1), (v0 + 1).clamp(max=h - 1)
    idx = torch.stack([v0 * w + u0, v0 * w + u1, v1 * w + u0, v1 * w + u1], -1)
    wts = torch.stack([(1 - fu) * (1 - fv), fu * (1 - fv), (1 - fu) * fv, fu * fv], -1)
    return idx, wts


def warp(old: Frame, k: Intrinsics, tile: Tile, c2w_np: np.ndarray, cfg: ReuseConfig) -> Warp:
    """The old frame reprojected to a new pose, with the pixels it vouches for (the module's steps 1-3)."""
    c2w = torch.from_numpy(np.asarray(c2w_np, np.float64))
    z_new = splat_depth(old, k, tile, c2w)
    o, d = _rays(k, tile, c2w)
    ext = kernels.cpu_ext() if kernels.enabled() else None
    rgb, depth, ok, age, coarse = (_warp_rays(old, o, d, z_new, c2w, cfg) if ext is None else
                                   _warp_fused(ext, old, o, d, z_new, c2w, cfg))
    h, w = tile.h, tile.w
    return Warp(rgb.reshape(h, w, 3), depth.reshape(h, w).float(), ok.reshape(h, w), age.reshape(h, w),
                coarse.reshape(h, w))


def _warp_fused(ext, old: Frame, o: Tensor, d: Tensor, z_new: Tensor, c2w: Tensor, cfg: ReuseConfig):
    """_warp_rays in the fused CPU kernel (csrc/reuse_cpu.cpp: two passes over the pixels, each ray's free-space
    test stopping at its first failing sample; some hundred tensor operations in the torch version)."""
    cam = [old.k.fl_x, old.k.fl_y, old.k.cx - 0.5 - old.tile.x, old.k.cy - 0.5 - old.tile.y]
    depth = old.depth.float()
    coarse = old.coarse if old.coarse is not None else torch.zeros(0, dtype=torch.bool)
    return ext.warp(o, d, z_new, torch.linalg.inv(torch.from_numpy(old.c2w)), torch.from_numpy(old.c2w),
                    c2w[:3, 2].contiguous(), cam, depth, old.reusable, discontinuous(depth, cfg.tolerance),
                    old.rgb.float(), old.age.to(torch.int16), coarse, _nearest_about(depth), cfg.tolerance,
                    cfg.min_depth, cfg.refresh, bool(cfg.cubic))


def _warp_rays(old: Frame, o: Tensor, d: Tensor, z_new: Tensor, c2w: Tensor, cfg: ReuseConfig):
    """warp's steps for new rays o + t d [n, 3] whose splatted depth is z_new [n]: their colour, depth, whether
    they are vouched for, age and coarseness."""
    old_w2c = torch.linalg.inv(torch.from_numpy(old.c2w))
    hit = torch.isfinite(z_new)
    # Surfaces: the new ray at its estimated depth, back in the old frame.
    u, v, z = _project(old.k, old.tile, old_w2c, o + d * torch.where(hit, z_new, 1.0)[:, None])
    # Empty space: the new ray's direction (a point at infinity) in the old frame.
    ue, ve, ze = _project(old.k, old.tile, old_w2c, o + d * 1e8)
    u, v, z = torch.where(hit, u, ue), torch.where(hit, v, ve), torch.where(hit, z, ze)
    oh, ow = old.tile.h, old.tile.w
    inside = (u >= 0) & (u <= ow - 1) & (v >= 0) & (v <= oh - 1) & (z > 0)
    idx, wts = _bilinear(old.depth, u, v)
    corner_depth = old.depth.reshape(-1)[idx].to(c2w)  # [n, 4]
    inv = torch.where(torch.isfinite(corner_depth), 1 / corner_depth, 0.0)
    counts = wts > 1e-6  # a corner of no weight does not count
    # A surface: the ray's depth agrees with the surface between the corners (inverse depth is linear across a
    # plane's image, so a slanted floor agrees). Beside a depth edge nothing between samples is known (the ray
    # may pass the silhouette and hit what is behind): such a corner serves only a ray landing on it (a still
    # head), at its own depth.
    edge = discontinuous(old.depth, cfg.tolerance).reshape(-1)[idx]
    own = ((corner_depth - z[:, None]).abs() <= cfg.tolerance * z[:, None]) & (wts >= ON_SAMPLE)
    corner_ok = old.reusable.reshape(-1)[idx] & (~edge | own | ~hit[:, None])
    surface = (torch.isfinite(corner_depth) | ~counts).all(-1) & (
        (1 / z - (inv * wts).sum(1)).abs() <= cfg.tolerance / z)
    empty = (torch.isinf(corner_depth) | ~counts).all(-1)
    ok = inside & (corner_ok | ~counts).all(-1) & torch.where(hit, surface, empty)
    ok &= seen_empty(old, o, d, torch.where(hit, z_new, torch.inf), ok, cfg)
    rgb = resample(old.rgb, u, v, idx, wts, ok) if cfg.cubic else (
        old.rgb.reshape(-1, 3)[idx].float() * wts[..., None].float()).sum(1)
    age = old.age.reshape(-1)[idx].amax(1) + 1
    coarse = (old.coarse.reshape(-1)[idx] & counts).any(1) if old.coarse is not None else torch.zeros_like(ok)
    ok &= age < 2 * cfg.refresh
    # Depth at the new pose: the old surface between the corners that count (as the test above has it) carried
    # over, so error does not build up frame on frame; a corner of no weight may be empty (inf) and is left out.
    d_old = 1 / (inv * wts).sum(1).clamp(min=1e-12)
    x_cam = torch.stack([(u + 0.5 + old.tile.x - old.k.cx) / old.k.fl_x * d_old,
                         -(v + 0.5 + old.tile.y - old.k.cy) / old.k.fl_y * d_old, -d_old], -1)
    x = x_cam @ torch.from_numpy(old.c2w[:3, :3]).T + torch.from_numpy(old.c2w[:3, 3])
    depth = torch.where(hit, -((x - o) @ c2w[:3, 2]), torch.inf)
    return rgb, depth, ok, age, coarse


def catmull_rom_weights(t: Tensor) -> Tensor:
    """[n, 4]: the cubic's weights of the taps at -1, 0, 1, 2 for a point t in [0, 1) past tap 0."""
    t2, t3 = t * t, t * t * t
    return torch.stack([-0.5 * t3 + t2 - 0.5 * t, 1.5 * t3 - 2.5 * t2 + 1, -1.5 * t3 + 2 * t2 + 0.5 * t,
                        0.5 * t3 - 0.5 * t2], -1)


def resample(img: Tensor, u: Tensor, v: Tensor, idx: Tensor, wts: Tensor, ok: Tensor) -> Tensor:
    """Colour at (u, v) of the old [h, w, 3] image, for the pixels `ok` (the rest: 0).  -> [n, 3] float

    A Catmull-Rom cubic, not bilinear: a pixel is resampled again every frame it is reused, and bilinear's blur
    compounds (on the trained room its PSNR against a fresh render fell from 40 to 34 dB over 30 frames).
    The cubic overshoots beside an edge, where its outer taps may lie on another surface; so, as temporal
    antialiasing does, the result is clamped to the range of the four corners the depth test vouched for."""
    h, w = img.shape[:2]
    out = torch.zeros(len(u), 3)
    j = ok.nonzero()[:, 0]
    if not j.numel():
        return out
    uj, vj = u[j], v[j]
    u0, v0 = uj.floor(), vj.floor()
    wu, wv = catmull_rom_weights(uj - u0), catmull_rom_weights(vj - v0)
    taps = torch.arange(-1, 3)
    cols = (u0.long()[:, None] + taps).clamp(0, w - 1)  # [m, 4]
    rows = (v0.long()[:, None] + taps).clamp(0, h - 1)
    flat = img.reshape(-1, 3).float()
    taps16 = flat[rows[:, :, None] * w + cols[:, None, :]]  # [m, 4, 4, 3]
    acc = torch.einsum("mr,mc,mrcx->mx", wv.float(), wu.float(), taps16)
    corners, counts = flat[idx[j]], (wts[j] > 1e-6)[..., None]  # [m, 4, 3], [m, 4, 1]
    lo = torch.where(counts, corners, torch.inf).amin(1)
    hi = torch.where(counts, corners, -torch.inf).amax(1)
    out[j] = torch.minimum(torch.maximum(acc, lo), hi)
    return out


def discontinuous(depth: Tensor, tolerance: float) -> Tensor:
    """[h, w] bool: pixels beside a depth edge. On a plane inverse depth is linear in the image, so its second
    difference along rows or columns is zero; more than the tolerance marks both sides of a jump (borders
    extrapolate linearly, so they are judged by their one inner neighbour). A NeRF's depth noise marks some
    pixels of smooth surfaces too: they are rendered again, never wrongly reused. (Marking only jumps past
    twice the tolerance, which noise rarely makes, reused more of the trained room but let a ray past a
    silhouette's grazing face be reused 10% off its depth: the property test found it.)"""
    inv = torch.where(torch.isfinite(depth), 1 / depth.double().clamp(min=1e-12), 0.0)
    edge = torch.zeros(depth.shape, dtype=torch.bool)
    for dim in (0, 1):
        n = inv.shape[dim]
        if n < 3:
            continue
        first, last = inv.narrow(dim, 0, 1), inv.narrow(dim, n - 1, 1)
        padded = torch.cat([2 * first - inv.narrow(dim, 1, 1), inv, 2 * last - inv.narrow(dim, n - 2, 1)], dim)
        second = padded.narrow(dim, 0, n) - 2 * inv + padded.narrow(dim, 2, n)
        edge |= second.abs() > tolerance * inv.abs().clamp(min=1e-12)
    return edge


def _nearest_about(depth: Tensor) -> Tensor:
    """[4, h, w]: the nearest depth among the pixels a point in each cell has weight on: the pixel alone, with the
    one to its right, with the one below, all four (a point on a pixel's row or column has none on the next).
    One lookup per point instead of four (the free-space test looks up some million points a frame)."""
    right = torch.cat([depth[:, 1:], depth[:, -1:]], 1)
    below = torch.cat([depth[1:], depth[-1:]], 0)
    diagonal = torch.cat([right[1:], right[-1:]], 0)
    pair = torch.minimum(depth, right)
    return torch.stack([depth, pair, torch.minimum(depth, below), torch.minimum(pair, torch.minimum(below, diagonal))])


def seen_empty(old: Frame, o: Tensor, d: Tensor, z: Tensor, candidates: Tensor, cfg: ReuseConfig,
               chunk: int = 1 << 14) -> Tensor:
    """[n] bool: the new ray from min_depth to depth z [n] (inf: to infinity) was seen empty by the old frame.

    Points along the ray, about a pixel apart in the old image (at most 65: a long step sideways spaces them
    wider, and its rays near the eye are then checked more coarsely), must each lie inside the old
    tile and in front of the nearest old surface around where they land (the four pixels about it). Anything
    that could stand on the ray unseen (out of the old view, behind an old surface, a face the old view saw
    edge-on) fails it. Only `candidates` are checked; the rest are False."""
    out = torch.zeros_like(candidates)
    idx = candidates.nonzero()[:, 0]
    if not idx.numel():
        return out
    w2c = torch.linalg.inv(torch.from_numpy(old.c2w))
    ends = [_project(old.k, old.tile, w2c, o + d[idx] * t[:, None])
            for t in (torch.full_like(z[idx], cfg.min_depth), torch.where(torch.isfinite(z[idx]), z[idx], 1e8))]
    span = torch.hypot(ends[0][0] - ends[1][0], ends[0][1] - ends[1][1])
    m = int(torch.nan_to_num(span, nan=64.0).clamp(max=63.0).max().ceil()) + 2
    s = torch.linspace(0, 1, m, dtype=z.dtype)
    oh, ow = old.tile.h, old.tile.w
    about = _nearest_about(old.depth.float()).reshape(-1)
    # A ray's points in the old camera are a + b t: per sample only their projection is left (in single
    # precision: a sample's place is needed to a hundredth of a pixel, not to double's).
    a = (w2c[:3, :3] @ o + w2c[:3, 3]).float()  # the new eye, one for all rays
    b = (d @ w2c[:3, :3].T).float()
    cam = [old.k.fl_x, old.k.fl_y, old.k.cx - 0.5 - old.tile.x, old.k.cy - 0.5 - old.tile.y]
    f = torch.tensor(cam)
    for i in range(0, len(idx), chunk):
        j = idx[i : i + chunk]
        inv = 1 / cfg.min_depth + s[None, :] * (1 / z[j, None] - 1 / cfg.min_depth)  # uniform in disparity
        t = 1 / inv.clamp(min=1e-8)
        tf = t.float()
        c = [a[q] + b[j, q, None] * tf for q in range(3)]  # [n, m] each
        zp = -c[2]
        zs = torch.where(zp > 1e-9, zp, torch.full_like(zp, 1e-9))
        u, v = f[0] * c[0] / zs + f[2], -f[1] * c[1] / zs + f[3]
        inside = (u >= -0.5) & (u <= ow - 0.5) & (v >= -0.5) & (v <= oh - 0.5) & (zp > 0)
        u, v = u.clamp(0, ow - 1), v.clamp(0, oh - 1)
        u0, v0 = (u + 1e-6).floor().clamp(max=ow - 1), (v + 1e-6).floor().clamp(max=oh - 1)  # 12.9999999 is 13
        which = (u - u0 > 1e-6).long() + 2 * (v - v0 > 1e-6).long()  # the neighbours a point has weight on
        nearest = about[which * (oh * ow) + v0.long() * ow + u0.long()]
        # Each stretch between two samples (within about a pixel of the old image) must lie in front of every
        # old surface about either end: a ray that pierces a surface between samples, on its way past an edge,
        # is caught. Only the stretch reaching the ray's end may touch a surface (within tolerance): its own.
        slack = torch.where(t[:, 1:] >= z[j, None] * (1 - cfg.tolerance), cfg.tolerance, 0.0)
        front = torch.minimum(nearest[:, :-1], nearest[:, 1:]) >= torch.maximum(zp[:, :-1], zp[:, 1:]) * (1 - slack)
        out[j] = inside.all(-1) & front.all(-1)
    return out


def refresh_due(tile: Tile, number: int, cfg: ReuseConfig) -> Tensor:
    """The pixels the rolling refresh renders this frame: 1/refresh of them in a fixed pattern that repeats
    every 16 pixels (a hash of the pixel, in image coordinates so bands of one image agree), a new set each frame
    until every pixel has had its turn."""
    v, u = torch.meshgrid(torch.arange(tile.h) + tile.y, torch.arange(tile.w) + tile.x, indexing="ij")
    phase = (u * 73856093 ^ v * 19349663) % cfg.refresh
    return phase == number % cfg.refresh
