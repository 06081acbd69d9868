"""Which rays of a frame are rendered, and the frame put together from them.

Per eye and tile, the planner keeps the last frame (reuse.py). For a new request it reprojects that frame to
the new pose, asks the renderer for the rays nothing vouches for (only those of the foveation's inset and
lattice: foveation.py), takes the surround's other pixels from the last frame where it can (coarse ones too)
and interpolates the rest from the lattice, and keeps the result for next time. With several renderers per
session each has its own planner, so each keeps the history of the frames or bands it renders. It reprojects
only where that pays: reprojection's measured cost against the render time of the rays it spares (Payoff).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import Tensor

from . import foveation, reuse
from .camera import Intrinsics, Tile

Render = Callable[[Tensor], dict]  # flat pixel indices [m] -> {"rgb" [m, 3], "depth" [m], "opacity" [m],
#                                     "asset_weight" [m]}
MAX_HISTORIES = 16  # eyes x tiles one renderer keeps a frame for (a re-shaped stream leaves old keys behind)
MAX_HISTORY_PIXELS = 2 * 2048 * 2048  # ... and pixels in all (14 bytes each: ~117 MB); the least recently used go


@dataclass
class Planned:
    rgb: Tensor  # [h, w, 3] float
    depth: Tensor  # [h, w] axis depth (scene units), inf where empty
    opacity: Tensor  # [h, w]
    rays: int  # rays rendered for this frame
    reused: int  # pixels taken from the last frame
    filled: int  # pixels interpolated from the foveation lattice


@dataclass
class Payoff:
    """Whether reprojecting pays, from its measured cost against the render time of the rays it spares: a
    scene that renders in a few milliseconds (lego and its empty sky) costs less to render than to reproject.
    Every PROBE-th frame of a history reprojects anyway, to measure the share again."""

    PROBE = 8
    ms_per_ray: float | None = None
    warp_ms_per_pixel: float | None = None
    spared: float = 0.5  # share of the frame's rays the last reprojection spared

    def worth(self, pixels: int, rays: int, number: int) -> bool:
        if self.ms_per_ray is None or self.warp_ms_per_pixel is None or number % self.PROBE == 0:
            return True
        return self.warp_ms_per_pixel * pixels <= self.spared * rays * self.ms_per_ray  # free: reproject

    def rendered(self, ms: float, rays: int) -> None:
        if rays >= 256:  # a handful of rays says more about overheads than about rays
            self.ms_per_ray = _average(self.ms_per_ray, ms / rays)

    def warped(self, ms: float, pixels: int, spared: float) -> None:
        self.warp_ms_per_pixel, self.spared = _average(self.warp_ms_per_pixel, ms / pixels), spared


def _average(old: float | None, new: float) -> float:
    return new if old is None else 0.7 * old + 0.3 * new


@dataclass
class Planner:
    cfg: reuse.ReuseConfig | None = field(default_factory=reuse.ReuseConfig)  # None: no reuse
    histories: dict = field(default_factory=dict)
    clock: Callable[[], float] = time.perf_counter
    payoff: Payoff = field(default_factory=Payoff)
    cubic_fill: bool = True  # the surround's colour from the lattice by a clamped cubic (False: linear, as before)

    def _previous(self, key, k: Intrinsics, tile: Tile, c2w: np.ndarray) -> reuse.Frame | None:
        old = self.histories.get(key) if self.cfg is not None else None
        if old is None or old.k != k or old.tile != tile or reuse.moved_too_far(old.c2w, c2w, self.cfg):
            return None
        return old

    def frame(self, key, k: Intrinsics, tile: Tile, c2w: np.ndarray, fovea: foveation.Fovea, render: Render,
              asset_mask: Tensor | None = None) -> Planned:
        """One frame of an eye's tile. asset_mask [h, w]: pixels an asset covers now (never reused).

        A ray (the inset's pixels and the surround's lattice) is rendered unless the last frame supplies it: the
        inset at full resolution, the surround coarse or not (ReuseConfig.accumulate). Any other pixel is taken
        from the last frame if it can be, else interpolated from the lattice. The inset is refreshed by reuse's
        rolling pattern, the surround's lattice where a pixel is `refresh` frames old (its other pixels are
        interpolated again from the lattice when their sources grow too old)."""
        h, w = tile.h, tile.w
        old = self._previous(key, k, tile, c2w)
        number = old.number + 1 if old is not None else 0
        accumulate = self.cfg is not None and self.cfg.accumulate
        rays, rows, cols = foveation.ray_mask(tile, fovea)
        if asset_mask is not None:
            rays = rays | asset_mask  # the assets are drawn at full resolution: so is what they are composited into
        n_rays = int(rays.sum())
        ok = coarse = torch.zeros(h, w, dtype=torch.bool)
        inset, warped = foveation.inset_mask(tile, fovea), None
        if old is not None and self.payoff.worth(h * w, n_rays, number):
            t0 = self.clock()
            warped = reuse.warp(old, k, tile, c2w, self.cfg)
            due = reuse.refresh_due(tile, number, self.cfg)
            if accumulate:
                due = (due & inset) | (rays & ~inset & (warped.age >= self.cfg.refresh))
            ok, coarse = warped.ok & ~due, warped.coarse
            if asset_mask is not None:
                ok &= ~asset_mask
        need = rays & ~(ok & ~(coarse & inset))  # the inset is drawn at full resolution: never a coarse pixel
        if warped is not None:
            self.payoff.warped((self.clock() - t0) * 1e3, h * w, float((rays & ~need).sum()) / max(n_rays, 1))
        idx = need.reshape(-1).nonzero()[:, 0]
        out = None
        if idx.numel():
            t0 = self.clock()
            out = render(idx)
            self.payoff.rendered((self.clock() - t0) * 1e3, int(idx.numel()))

        rgb, depth = torch.zeros(h * w, 3), torch.full((h * w,), torch.inf)
        opacity, reusable = torch.zeros(h * w), torch.zeros(h * w, dtype=torch.bool)
        age = torch.zeros(h * w, dtype=torch.long)
        okf, kept_coarse = ok.reshape(-1), coarse.reshape(-1).clone()
        if warped is not None:
            rgb[okf], depth[okf] = warped.rgb.reshape(-1, 3)[okf], warped.depth.reshape(-1)[okf]
            opacity[okf] = torch.isfinite(depth[okf]).float()
            reusable[okf], age[okf] = True, warped.age.reshape(-1)[okf].long()
        if out is not None:
            op = out["opacity"].float()
            cfg = self.cfg or reuse.ReuseConfig()
            solid, empty = op >= cfg.surface, op <= cfg.empty
            rgb[idx], opacity[idx], age[idx], kept_coarse[idx] = out["rgb"].float(), op, 0, False
            depth[idx] = torch.where(empty, torch.inf, out["depth"].float())
            reusable[idx] = (solid | empty) & (out["asset_weight"] <= 0)
        filled = ~(okf | need.reshape(-1))
        if filled.any():
            self._fill(rgb, depth, opacity, filled, rows, cols, h, w, self.cubic_fill)
            if accumulate:
                reusable[filled], kept_coarse[filled] = self._smooth(depth, reusable, rows, cols, h, w)[filled], True
        self._keep(key, k, tile, c2w, rgb, depth, reusable, age, kept_coarse, number)
        reused = okf & ~need.reshape(-1)
        return Planned(rgb.reshape(h, w, 3), depth.reshape(h, w), opacity.reshape(h, w), int(idx.numel()),
                       int(reused.sum()), int(filled.sum()))

    @staticmethod
    def _fill(rgb, depth, opacity, filled, rows, cols, h, w, cubic: bool) -> None:
        """The surround's pixels that are neither rays nor reused, from the lattice's: colour by the cubic (or
        linearly), inverse depth and opacity linearly (inverse depth is linear across a plane's image)."""
        inv = torch.where(torch.isfinite(depth), 1 / depth.clamp(min=1e-9), 0.0)
        stack = torch.cat([inv[:, None], opacity[:, None]], 1).reshape(h, w, 2)
        f = foveation.fill(stack, rows, cols).reshape(-1, 2)[filled]
        rgb[filled] = foveation.fill(rgb.reshape(h, w, 3), rows, cols, cubic).reshape(-1, 3)[filled]
        opacity[filled] = f[:, 1]
        depth[filled] = torch.where(f[:, 0] > 1e-9, 1 / f[:, 0].clamp(min=1e-9), torch.inf)

    def _smooth(self, depth, reusable, rows, cols, h, w) -> Tensor:
        """[h * w] bool: pixels whose lattice cell is one smooth surface (or empty space) of reusable rays, where
        an interpolated pixel may be kept as a coarse source. Across an edge it is of neither side."""
        grid = depth.reshape(h, w)[rows][:, cols]
        bad = torch.zeros(h, w)
        bad[rows[:, None], cols[None, :]] = (~reusable.reshape(h, w)[rows][:, cols] |
                                            reuse.discontinuous(grid, self.cfg.tolerance)).float()
        return foveation.fill(bad, rows, cols).reshape(-1) <= 1e-6

    def _keep(self, key, k, tile, c2w, rgb, depth, reusable, age, coarse, number) -> None:
        """Keep this frame for the key's next request; the least recently used histories go past the limits."""
        if self.cfg is None:
            return
        h, w = tile.h, tile.w
        self.histories.pop(key, None)  # re-inserted last: the dict's order is the order of use
        while self.histories and (len(self.histories) >= MAX_HISTORIES or
                                  sum(f.tile.w * f.tile.h for f in self.histories.values()) + w * h
                                  > MAX_HISTORY_PIXELS):
            self.histories.pop(next(iter(self.histories)))
        if w * h > MAX_HISTORY_PIXELS:
            return
        self.histories[key] = reuse.Frame(k, tile, np.asarray(c2w, np.float64).copy(),
                                          rgb.reshape(h, w, 3).half(), depth.reshape(h, w), reusable.reshape(h, w),
                                          age.reshape(h, w).to(torch.int16), number, coarse.reshape(h, w))
