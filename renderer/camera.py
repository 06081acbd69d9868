"""Pinhole cameras in the NeRF / instant-ngp convention.

Camera-to-world 4x4 matrices with OpenGL camera axes: +x right, +y up, the camera
looks along -z. Pixel (u, v) has v pointing down the image and its centre at
(u + 0.5, v + 0.5). Depth everywhere in the product is distance along the camera
axis (-z in camera space), never along the ray.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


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


def camera_directions(k: Intrinsics, tile: Tile | None = None) -> np.ndarray:
    """Un-normalised camera-space ray directions with z = -1.  [h, w, 3]

    Because z = -1, a distance t along such a direction *is* depth along the axis.
    """
    t = tile or Tile.full(k)
    u = np.arange(t.x, t.x + t.w, dtype=np.float64) + 0.5
    v = np.arange(t.y, t.y + t.h, dtype=np.float64) + 0.5
    uu, vv = np.meshgrid(u, v)
    return np.stack([(uu - k.cx) / k.fl_x, -(vv - k.cy) / k.fl_y, -np.ones_like(uu)], axis=-1)


def world_rays(k: Intrinsics, c2w: np.ndarray, tile: Tile | None = None):
    """Rays of every pixel of a tile.

    Returns origins [n, 3], unit directions [n, 3] and axis_per_unit [n]: the
    depth along the camera axis per unit of distance along the ray.
    """
    d_cam = camera_directions(k, tile).reshape(-1, 3)
    norm = np.linalg.norm(d_cam, axis=-1)
    d_world = d_cam @ c2w[:3, :3].T / norm[:, None]
    origins = np.broadcast_to(c2w[:3, 3], d_world.shape)
    return origins.astype(np.float32), d_world.astype(np.float32), (1.0 / norm).astype(np.float32)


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
