"""Foveated rendering: a full-resolution inset around the foveal centre, a coarser surround.

A lens is sharp at its centre and the eye sees detail only where it looks, so the periphery can be rendered at a
fraction of the resolution. Inside the inset (a disc of `radius` pixels around the centre) every pixel is a ray;
outside it only the pixels of a lattice `stride` apart are, and the rest are interpolated from them. The lattice
is anchored to the whole image, not the tile, so the bands of one image join without a seam, and it always
includes each tile's first and last rows and columns so nothing is extrapolated.

`stride` need not be a whole number: dynamic resolution (encoder/resolution.py) moves it smoothly.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from .camera import Tile
from .reuse import catmull_rom_weights


@dataclass(frozen=True)
class Fovea:
    x: float = 0.0  # foveal centre, pixels of the whole eye image
    y: float = 0.0
    radius: float = 0.0  # pixels; 0: no inset (the whole image at `stride`)
    stride: float = 1.0  # surround: one ray per stride x stride pixels; 1: no foveation

    @property
    def full(self) -> bool:
        return self.stride <= 1.0


def lattice(start: int, length: int, stride: float) -> Tensor:
    """Positions (relative to `start`) of the lattice lines crossing [start, start + length), plus both ends."""
    first = int(start // stride)
    ks = torch.arange(first, int((start + length) // stride) + 2, dtype=torch.float64)
    pos = (ks * stride).floor().long() - start
    pos = pos[(pos >= 0) & (pos < length)]
    return torch.unique(torch.cat([pos, torch.tensor([0, length - 1])]))


def inset_mask(tile: Tile, f: Fovea) -> Tensor:
    """[h, w] bool: pixels inside the inset (all of them when not foveated)."""
    if f.full:
        return torch.ones(tile.h, tile.w, dtype=torch.bool)
    v, u = torch.meshgrid(torch.arange(tile.h) + tile.y + 0.5, torch.arange(tile.w) + tile.x + 0.5, indexing="ij")
    return (u - f.x) ** 2 + (v - f.y) ** 2 <= f.radius**2


def ray_mask(tile: Tile, f: Fovea) -> tuple[Tensor, Tensor, Tensor]:
    """[h, w] bool of the pixels that are rays (inset and lattice), and the lattice's rows and columns."""
    rows, cols = lattice(tile.y, tile.h, f.stride), lattice(tile.x, tile.w, f.stride)
    on = torch.zeros(tile.h, tile.w, dtype=torch.bool)
    on[rows[:, None], cols[None, :]] = True
    return on | inset_mask(tile, f), rows, cols


def _interp_axis(values: Tensor, at: Tensor, n: int, dim: int, cubic: bool = False) -> Tensor:
    """Interpolation along `dim` from samples at integer positions `at` to all of 0..n-1: linear, or a
    Catmull-Rom cubic clamped to the two samples either side (so it never overshoots across an edge)."""
    m = len(at)
    if m == 1:
        return values.index_select(dim, torch.zeros(n, dtype=torch.long))
    x = torch.arange(n, dtype=torch.float64)
    j = torch.searchsorted(at.double(), x, right=True).clamp(1, m - 1)
    a, b = at[j - 1].double(), at[j].double()
    t = ((x - a) / (b - a)).clamp(0, 1)
    lo, hi = values.index_select(dim, j - 1), values.index_select(dim, j)
    shape = [1] * values.dim()
    shape[dim] = n
    if not cubic:
        return lo + (hi - lo) * t.to(values.dtype).reshape(shape)
    w = catmull_rom_weights(t).to(values.dtype)
    taps = [values.index_select(dim, (j - 2).clamp(min=0)), lo, hi, values.index_select(dim, (j + 1).clamp(max=m - 1))]
    acc = sum(tap * w[:, q].reshape(shape) for q, tap in enumerate(taps))
    return torch.minimum(torch.maximum(acc, torch.minimum(lo, hi)), torch.maximum(lo, hi))


def fill(img: Tensor, rows: Tensor, cols: Tensor, cubic: bool = False) -> Tensor:
    """The image interpolated from its lattice pixels only.  img [h, w, ...] -> same shape. Linear (what depth
    and masks want: inverse depth is linear across a plane's image) or, for colour, a clamped cubic: on the
    trained room 0.4-0.6 dB closer to the full render at strides 2 and 3 (bench-render-less --before-linear-fill)."""
    h, w = img.shape[:2]
    coarse = img[rows][:, cols]
    return _interp_axis(_interp_axis(coarse, rows, h, 0, cubic), cols, w, 1, cubic)
