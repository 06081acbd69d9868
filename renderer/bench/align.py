"""Comparing estimated camera poses with ground truth, up to a similarity (SfM has no scale)."""

from __future__ import annotations

import numpy as np


def similarity(src: np.ndarray, dst: np.ndarray):
    """Umeyama: s, R, t minimising |dst - (s R src + t)|^2.  src, dst [n, 3]"""
    mu_s, mu_d = src.mean(0), dst.mean(0)
    a, b = src - mu_s, dst - mu_d
    u, sig, vt = np.linalg.svd(b.T @ a / len(src))
    e = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        e[2, 2] = -1
    r = u @ e @ vt
    s = float(np.trace(np.diag(sig) @ e) / a.var(0).sum())
    return s, r, mu_d - s * r @ mu_s


def camera_centre_errors(est_c2w: np.ndarray, gt_c2w: np.ndarray) -> dict:
    """Errors of camera centres after similarity alignment, absolute (GT units) and
    relative to the scene size (the diagonal of the GT centres' bounding box)."""
    s, r, t = similarity(est_c2w[:, :3, 3], gt_c2w[:, :3, 3])
    aligned = (s * est_c2w[:, :3, 3] @ r.T) + t
    err = np.linalg.norm(aligned - gt_c2w[:, :3, 3], axis=1)
    size = float(np.linalg.norm(gt_c2w[:, :3, 3].max(0) - gt_c2w[:, :3, 3].min(0)))
    rot_err = [np.degrees(np.arccos(np.clip((np.trace(g[:3, :3].T @ r @ e[:3, :3]) - 1) / 2, -1, 1)))
               for e, g in zip(est_c2w, gt_c2w, strict=True)]
    return {"mean": float(err.mean()), "max": float(err.max()), "scene_size": size,
            "mean_relative": float(err.mean() / size), "max_relative": float(err.max() / size),
            "max_rotation_deg": float(np.max(rot_err)), "scale": s}
