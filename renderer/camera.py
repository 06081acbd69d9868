"""Pinhole cameras in the NeRF / instant-ngp convention.

Camera-to-world 4x4 matrices with OpenGL camera axes: +x right, +y up, the camera
looks along -z. Pixel (u, v) has v pointing down the image and its centre at
(u + 0.5, v + 0.5). Depth everywhere in the product is distance along the camera
axis (-z in camera space), never along the ray.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def fitted_size(size: tuple[int, int], max_side: int) -> tuple[int, int]:
    """A w x h image's size once scaled down to max_side (never up)."""
    s = min(1.0, max_side / max(size))
    return (round(size[0] * s), round(size[1] * s)) if s < 1.0 else size


@dataclass(frozen=True)
class Intrinsics:
    fl_x: float
    fl_y: float
    cx: float
    cy: float
    w: int
    h: int

    def scaled(self, w: int, h: int) -> Intrinsics:
        """The same camera resampled to w x h pixels."""
        sx, sy = w / self.w, h / self.h
        return Intrinsics(self.fl_x * sx, self.fl_y * sy, self.cx * sx, self.cy * sy, w, h)

    def fitted(self, max_side: int | None) -> Intrinsics:
        """The camera scaled down so its longest side is at most max_side (never up; None: as it is)."""
        size = fitted_size((self.w, self.h), max_side) if max_side else (self.w, self.h)
        return self if size == (self.w, self.h) else self.scaled(*size)

    def as_dict(self) -> dict:
        return {"fl_x": self.fl_x, "fl_y": self.fl_y, "cx": self.cx, "cy": self.cy, "w": self.w, "h": self.h}


@dataclass(frozen=True)
class Tile:
    """A rectangle of an image, in pixels: the unit of work a renderer is asked for."""

    x: int
    y: int
    w: int
    h: int

    @staticmethod
    def full(k: Intrinsics) -> Tile:
        return Tile(0, 0, k.w, k.h)


# One ray generator and one box test for numpy (the ONNX renderer, which has no torch) and torch (training
# and the torch renderer): the functions below use only what both array libraries spell the same way.

def _xp(a):
    """The array library of `a`: numpy (arrays and plain numbers), or torch (imported only when a tensor is
    passed)."""
    if isinstance(a, (np.ndarray, np.generic, float, int)):
        return np
    import torch

    return torch


def _arange(n: int, like):
    xp = _xp(like)
    return np.arange(n, dtype=np.float64) if xp is np else xp.arange(n, device=like.device, dtype=like.dtype)


def _directions(k: Intrinsics, u, v):
    """Camera-space directions through pixel centres (u, v), z = -1: distance along one is axis depth."""
    xp = _xp(u)
    return xp.stack([(u + 0.5 - k.cx) / k.fl_x, -(v + 0.5 - k.cy) / k.fl_y, -xp.ones_like(u)], -1)


def tile_pixels(t: Tile, like):
    """Column and row of every pixel of a tile, rows first, as arrays like `like` (library, device)."""
    i = _arange(t.w * t.h, like)
    return i % t.w + t.x, i // t.w + t.y


def camera_directions(k: Intrinsics, tile: Tile | None = None) -> np.ndarray:
    """Un-normalised camera-space ray directions with z = -1.  [h, w, 3]

    Because z = -1, a distance t along such a direction *is* depth along the axis.
    """
    t = tile or Tile.full(k)
    u, v = tile_pixels(t, np.zeros(0))
    return _directions(k, u, v).reshape(t.h, t.w, 3)


def pixel_rays(k: Intrinsics, c2w, u, v):
    """Rays through pixel centres, numpy or torch.  c2w [4, 4] or one per pixel [n, 4, 4], u, v [n]
    -> origins [n, 3], unit directions [n, 3], axis_per_unit [n] (axis depth per unit along the ray)."""
    xp = _xp(u)
    d_cam = _directions(k, u, v)
    norm = ((d_cam * d_cam).sum(-1)) ** 0.5
    d = xp.einsum("...ij,...j->...i", c2w[..., :3, :3], d_cam / norm[:, None])
    return xp.broadcast_to(c2w[..., :3, 3], d.shape), d, 1.0 / norm


def tile_rays(k: Intrinsics, c2w, tile: Tile | None = None):
    """Rays of every pixel of a tile, rows first (pixel_rays with one camera)."""
    u, v = tile_pixels(tile or Tile.full(k), c2w)
    return pixel_rays(k, c2w, u, v)


def ray_aabb(o, d, aabb, near_min: float = 0.0):
    """Entry and exit distance of each ray in the box, numpy or torch.  [n, 3], [n, 3], [2, 3] -> [n], [n]

    Rays parallel to a face use huge slab bounds; a ray that misses gets near = far.
    """
    xp = _xp(o)
    safe = xp.where(abs(d) < 1e-12, 1e-12, d)
    t0, t1 = (aabb[0] - o) / safe, (aabb[1] - o) / safe
    near = xp.amax(xp.minimum(t0, t1), -1).clip(min=near_min)
    return near, xp.maximum(xp.amin(xp.maximum(t0, t1), -1), near)


def gl_projection(k: Intrinsics, near: float, far: float) -> np.ndarray:
    """OpenGL projection matrix that reproduces these intrinsics exactly (row-major)."""
    return np.array(
        [
            [2 * k.fl_x / k.w, 0, 1 - 2 * k.cx / k.w, 0],
            [0, 2 * k.fl_y / k.h, 2 * k.cy / k.h - 1, 0],
            [0, 0, -(far + near) / (far - near), -2 * far * near / (far - near)],
            [0, 0, -1, 0],
        ],
        dtype=np.float64,
    )


def look_at(eye, target, up=(0.0, 1.0, 0.0)) -> np.ndarray:
    """Camera-to-world matrix of a camera at eye looking at target (OpenGL axes)."""
    eye, target, up = (np.asarray(a, dtype=np.float64) for a in (eye, target, up))
    back = eye - target
    back /= np.linalg.norm(back)
    right = np.cross(up, back)
    right /= np.linalg.norm(right)
    true_up = np.cross(back, right)
    c2w = np.eye(4)
    c2w[:3, 0], c2w[:3, 1], c2w[:3, 2], c2w[:3, 3] = right, true_up, back, eye
    return c2w
