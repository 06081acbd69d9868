"""Sparse points for photos whose poses are given, so a posed set is put on its floor in metres as an SfM
scene is (alignment.py).

Given poses come in any frame and unit (instant-ngp's are rescaled and z-up; NeRF's synthetic sets are
z-up), so only points on the floor can say where it is. The points come from SIFT features, matched pairs and
pycolmap's point triangulator with the given poses and cameras held fixed: the mapping step of SfM, skipped.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .alignment import align, rotation_to
from .artifact import Poses
from .features import extract, match


def opencv_w2c(c2w: np.ndarray) -> np.ndarray:
    """OpenGL camera-to-world (y up, z back) -> COLMAP's cam_from_world (y down, z forward), [3, 4]."""
    c = np.array(c2w, dtype=np.float64)
    c[:3, 1:3] *= -1
    return np.linalg.inv(c)[:3]


def triangulate(poses: Poses, images: Path, work: Path, matching: str, max_features: int, log):
    """A COLMAP model of the posed photos under `images` (paths as in their frames, less `images/`), with the
    points their matched features triangulate to, in the poses' frame. -> pycolmap.Reconstruction"""

    names = [f.file_path.removeprefix("images/") for f in poses.frames]
    cams = [poses.camera(f) for f in poses.frames]
    groups: dict = {}
    for name, k in zip(names, cams, strict=True):
        groups.setdefault(k, []).append(name)
    db = work / "points.db"
    t0 = time.perf_counter()
    try:
        rec = _triangulated(poses, names, groups, images, db, work, matching, max_features, log)
    finally:
        db.unlink(missing_ok=True)
        (work / "visual-index.bin").unlink(missing_ok=True)
    log(f"points: {rec.num_points3D()} triangulated from the given poses in {time.perf_counter() - t0:.1f}s")
    return rec


def _triangulated(poses, names, groups, images, db, work, matching, max_features, log):
    import pycolmap

    extract(list(groups.values()), images, db, max_features, log)
    match(db, len(names), matching == "sequential", matching, log)
    rec = pycolmap.Reconstruction()
    with pycolmap.Database.open(db) as database:
        for k, group in groups.items():
            img = database.read_image_with_name(group[0])
            cam = pycolmap.Camera(model="PINHOLE", width=k.w, height=k.h, params=[k.fl_x, k.fl_y, k.cx, k.cy],
                                  camera_id=img.camera_id)
            database.update_camera(cam)
            rec.add_camera_with_trivial_rig(cam)
        for name, f in zip(names, poses.frames, strict=True):
            img = database.read_image_with_name(name)
            rec.add_image_with_trivial_frame(pycolmap.Image(name=name, camera_id=img.camera_id,
                                                            image_id=img.image_id),
                                             pycolmap.Rigid3d(opencv_w2c(f.c2w)))
    (work / "triangulated").mkdir(exist_ok=True)
    return pycolmap.triangulate_points(rec, db, images, work / "triangulated")


def place_on_floor(poses: Poses, rec, camera_height_m: float | None, log) -> tuple[np.ndarray, dict]:
    """scene_from_xr for a posed set from its triangulated points: the floor found in a frame turned so the
    cameras' mean up is +y (alignment.find_floor looks below the cameras), then turned back to the poses'.
    No floor found: the identity, with a warning (the poses' frame is kept, as without a camera height)."""
    points = np.array([p.xyz for p in rec.points3D.values()]).reshape(-1, 3)  # too few: find_floor finds none
    c2ws = np.stack([f.c2w for f in poses.frames])
    turn = np.eye(4)
    turn[:3, :3] = rotation_to(c2ws[:, :3, 1].mean(0), np.array([0.0, 1.0, 0.0]))
    xr, basis = align(points @ turn[:3, :3].T, turn @ c2ws, camera_height_m, log)
    return (np.linalg.inv(turn) @ xr if basis else xr), basis
