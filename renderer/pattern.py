"""The synthetic renderer's world, ray-cast exactly: what tests and benchmarks stream without a NeRF.

Two surfaces with red bars, so both where a frame lands and its parallax can be measured on screen:
a near board (the plane z = -BOARD_Z, between heights BOARD_Y, 8 cm stripes, blue 200) and a far
cylinder (radius FAR_R about the vertical through the origin, 4 degree bars, blue 20), and above the
board a post nearer still (the plane z = -POST_Z between POST_X and heights POST_Y, red 230, blue 200), whose
sides a moving head sees past. Which stripes and
bars are bright is a fixed random choice by their number, not every other one: a shift shows as a shift, where a
periodic pattern would look the same one period on. Green marks the
eye (60 + 150 x eye); the top eighth of every image is a flat red 128 with no depth, so a client that flips
the image shows it at the bottom. Depth is along the camera axis, in metres, as the NeRF renderer's is.
"""

from __future__ import annotations

import numpy as np

from .camera import Intrinsics, Tile

BOARD_Z, BOARD_Y, BOARD_STRIPE = 1.2, (0.9, 1.3), 0.08
FAR_R, FAR_BAR = 20.0, np.radians(4.0)
POST_Z, POST_X, POST_Y = 0.8, (0.05, 0.15), (1.4, 2.4)
BRIGHT = np.random.default_rng(7).integers(0, 2, 4096)  # which stripe is bright, by its number


def _cylinder(o: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Distance along d (unit-less: d as given) to the cylinder x^2 + z^2 = FAR_R^2 from inside."""
    a = d[..., 0] ** 2 + d[..., 2] ** 2
    b = 2 * (o[0] * d[..., 0] + o[2] * d[..., 2])
    c = o[0] ** 2 + o[2] ** 2 - FAR_R**2
    disc = np.maximum(b * b - 4 * a * c, 0.0)
    return (-b + np.sqrt(disc)) / np.maximum(2 * a, 1e-12)


def render(k: Intrinsics, c2w: np.ndarray, tile: Tile, eye: int,
           flag_top: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """RGB8 [h, w, 3] and axis depth [h, w] (float32 metres, inf where nothing) of one tile; flag_top False:
    the world alone, without the head-locked top band."""
    # camera.camera_directions' rays (z = -1: a distance t along one is axis depth t), in float32 rows and
    # columns: the synthetic renderer must cost little next to the render times it is told to take
    u = ((np.arange(tile.x, tile.x + tile.w, dtype=np.float32) + 0.5 - k.cx) / k.fl_x)[None, :, None]
    v = (-(np.arange(tile.y, tile.y + tile.h, dtype=np.float32) + 0.5 - k.cy) / k.fl_y)[:, None, None]
    r = c2w[:3, :3].astype(np.float32)
    d = u * r[:, 0] + v * r[:, 1] - r[:, 2]
    o = c2w[:3, 3].astype(np.float32)
    t_far = _cylinder(o, d)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_board = np.where(d[..., 2] < -1e-9, (-BOARD_Z - o[2]) / d[..., 2], np.inf)
    hit_y = o[1] + t_board * d[..., 1]
    board = np.isfinite(t_board) & (t_board > 0) & (t_board < t_far) & (hit_y >= BOARD_Y[0]) & (hit_y <= BOARD_Y[1])
    x_board = o[0] + t_board * d[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t_post = np.where(d[..., 2] < -1e-9, (-POST_Z - o[2]) / d[..., 2], np.inf)
    px, py = o[0] + t_post * d[..., 0], o[1] + t_post * d[..., 1]
    post = (np.isfinite(t_post) & (t_post > 0) & (t_post < t_far) & (px >= POST_X[0]) & (px <= POST_X[1])
            & (py >= POST_Y[0]) & (py <= POST_Y[1]))
    board &= ~post | (t_board < t_post)
    post &= ~board
    p_far = o + t_far[..., None] * d
    azimuth = np.arctan2(p_far[..., 0], -p_far[..., 2])
    number = np.where(board, np.floor(x_board / BOARD_STRIPE), np.floor(azimuth / FAR_BAR) + 1000)
    bright = BRIGHT[np.nan_to_num(number).astype(np.int64) % len(BRIGHT)]
    red = np.where(post, 230, bright * 200 + 30).astype(np.uint8)
    depth = np.where(post, t_post, np.where(board, t_board, t_far)).astype(np.float32)
    top = (np.arange(tile.y, tile.y + tile.h) < (k.h // 8 if flag_top else 0))[:, None]
    red, depth = np.where(top, 128, red).astype(np.uint8), np.where(top, np.inf, depth).astype(np.float32)
    green = np.full_like(red, 60 + 150 * eye)
    blue = np.where((board | post) & ~top, 200, 20).astype(np.uint8)
    return np.stack([red, green, blue], -1), depth
