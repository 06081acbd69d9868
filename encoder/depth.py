"""Each frame's depth, carried in the same H.264 picture as its colour, for the client's reprojection.

Under the side-by-side colour sits a strip of grey levels: the eyes' depth maps side by side at
1/SCALE of the colour's resolution (one sample per SCALE x SCALE block, its centre pixel), each level
round(NEAR / depth x LEVELS). Inverse depth is what reprojection needs evenly: an image point moves by
baseline x focal / depth, so a uniform step in 1/depth is a uniform step in parallax (0.018 m^-1 here:
one level misplaces a point by 0.55 px after a 10 cm head move at a 300 px focal length, whatever its
depth). LEVELS is 219 because the stream is limited-range video: luma 16..235 carries 219 steps, and a
level written as grey round(level x 255 / 219) comes back from any decoder's conversion exactly, where
256 levels would lose one in two to rounding. Level 0 is "no surface or unknown" (sky, a renderer's
inf or NaN): the client puts it far away, where reprojection is rotational. Nearer than NEAR clamps.

One picture rather than a second stream: colour and depth of a frame arrive, and are lost, together, and
a grey strip of a quarter the rows costs few bytes (renderer/bench/reproject.py measures how many).
"""

from __future__ import annotations

import numpy as np

SCALE = 4  # colour pixels per depth sample, each way
NEAR = 0.25  # metres: the nearest depth told apart; level LEVELS
LEVELS = 219  # luma steps of limited-range video


def samples(n: int) -> np.ndarray:
    """The pixel each depth sample reads along a side of n colour pixels: its block's centre (the last
    block's last pixel when the side is not a multiple of SCALE)."""
    return np.minimum(np.arange(-(-n // SCALE)) * SCALE + SCALE // 2, n - 1)


def strip_rows(height: int) -> int:
    """Rows of the strip under a colour picture `height` rows high (even, for 4:2:0)."""
    n = len(samples(height))
    return n + n % 2


def levels(depth: np.ndarray) -> np.ndarray:
    """Depth in metres (any float array) as levels 0..LEVELS of NEAR / depth; NaN, inf, zero and negative
    depths (nothing there, or a renderer's garbage) become 0."""
    d = np.asarray(depth, np.float32)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(np.isfinite(d) & (d > 0), NEAR / d, 0.0)
    return np.clip(np.round(inv * LEVELS), 0, LEVELS).astype(np.uint8)


def grey(level: np.ndarray) -> np.ndarray:
    return np.round(level.astype(np.float32) * 255 / LEVELS).astype(np.uint8)


def luma(rgb: np.ndarray) -> np.ndarray:
    """The grey a decoded pixel was sent as: its BT.601 luma (the stream's matrix). Reading luma rather
    than one channel cancels chroma bled from the colour above the strip."""
    return np.asarray(rgb, np.float32) @ np.array([0.299, 0.587, 0.114], np.float32)


def metres(grey_value: np.ndarray) -> np.ndarray:
    """A decoded grey value back to depth in metres (inf for level 0): the client's reading."""
    level = np.round(np.asarray(grey_value, np.float32) * LEVELS / 255)
    with np.errstate(divide="ignore"):
        return np.where(level > 0, NEAR * LEVELS / level, np.inf)


def strip(depth: np.ndarray, eye_width: int, eyes: int) -> np.ndarray:
    """The strip for a side-by-side depth map [h, eyes x eye_width] (metres): uint8 RGB [strip_rows(h),
    eyes x eye_width, 3], each eye's samples at column eye x ceil(eye_width / SCALE)."""
    h, width = depth.shape
    ys, xs = samples(h), samples(eye_width)
    out = np.zeros((strip_rows(h), width), np.uint8)
    for e in range(eyes):
        block = depth[ys][:, e * eye_width + xs]
        out[: len(ys), e * len(xs) : (e + 1) * len(xs)] = grey(levels(block))
    return np.repeat(out[..., None], 3, axis=2)  # grey: chroma neutral, the level in luma


def unstrip(picture: np.ndarray, height: int, eye_width: int, eyes: int) -> list[np.ndarray]:
    """What a client reads back from a decoded picture [height + rows, width, 3]: each eye's depth
    samples in metres (inf for level 0). For tests and benchmarks; the browser does this in a shader."""
    ny, nx = len(samples(height)), len(samples(eye_width))
    g = luma(picture[height : height + ny])
    return [metres(g[:, e * nx : (e + 1) * nx]) for e in range(eyes)]


def describe(height: int, eye_width: int) -> dict:
    """The config message's "depth": where the strip starts and how to read it."""
    return {"top": height, "rows": strip_rows(height), "scale": SCALE, "near": NEAR, "levels": LEVELS,
            "samples": [len(samples(eye_width)), len(samples(height))]}
