"""Lens distortion of given-pose photo sets, removed before training (the field assumes pinhole rays).

instant-ngp and nerfstudio write OpenCV's coefficients beside the intrinsics (`k1 k2 p1 p2`, optionally `k3`,
or `k1..k4` with `camera_model: OPENCV_FISHEYE`). pycolmap's undistorter (the one SfM scenes already go
through) warps each photo to the largest pinhole view without blank borders.
"""

from __future__ import annotations

import math

import numpy as np

from .artifact import ArtifactError
from .camera import Intrinsics

_COEFFS = ("k1", "k2", "k3", "k4", "k5", "k6", "p1", "p2")


def distortion(meta: dict, where) -> dict[str, float]:
    """The nonzero distortion coefficients a transforms file gives (empty: a pinhole camera)."""
    out = {}
    for name in _COEFFS:
        if name in meta:
            try:
                v = float(meta[name])
            except (TypeError, ValueError):
                raise ArtifactError(f"{where}: distortion {name} is not a number") from None
            if not math.isfinite(v) or abs(v) > 100:
                raise ArtifactError(f"{where}: distortion {name} = {v} is out of range")
            if v:
                out[name] = v
    return out


class Undistorter:
    """One camera's photos warped to one pinhole camera (the same for every photo of the set)."""

    def __init__(self, k: Intrinsics, coeffs: dict[str, float], model: str | None, where):
        import pycolmap

        c = {n: coeffs.get(n, 0.0) for n in _COEFFS}
        if model == "OPENCV_FISHEYE":
            name, extra = "OPENCV_FISHEYE", [c["k1"], c["k2"], c["k3"], c["k4"]]
        elif any(c[n] for n in ("k4", "k5", "k6")):
            raise ArtifactError(f"{where}: distortion k4..k6 without camera_model OPENCV_FISHEYE is not supported")
        elif c["k3"]:
            name, extra = "FULL_OPENCV", [c["k1"], c["k2"], c["p1"], c["p2"], c["k3"], 0.0, 0.0, 0.0]
        else:
            name, extra = "OPENCV", [c["k1"], c["k2"], c["p1"], c["p2"]]
        self.distorted = pycolmap.Camera(model=name, width=k.w, height=k.h,
                                         params=[k.fl_x, k.fl_y, k.cx, k.cy, *extra])
        self.options = pycolmap.UndistortCameraOptions()
        cam = pycolmap.undistort_camera(self.options, self.distorted)
        fx, fy, cx, cy = (float(v) for v in cam.params[:4])
        self.intrinsics = Intrinsics(fx, fy, cx, cy, int(cam.width), int(cam.height))

    def __call__(self, rgb: np.ndarray) -> np.ndarray:
        """[h, w, 3] uint8 at the distorted camera's size -> the pinhole photo."""
        import pycolmap

        bitmap = pycolmap.Bitmap.from_array(np.ascontiguousarray(rgb))
        out, _ = pycolmap.undistort_image(self.options, bitmap, self.distorted)
        return out.to_array()
