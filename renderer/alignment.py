"""An SfM scene placed in the headset's world: floor at y = 0, metres, from the sparse points and the cameras.

SfM knows neither gravity nor scale. Gravity starts as the cameras' mean up (normalise_sfm) and is refined
to the normal of the floor: the lowest horizontal plane under the cameras that holds a good share of the
points (a room's table tops are planes too, but higher). Scale comes from what a user knows: how high the
camera was held above that floor (1.5 m for a handheld capture unless told). The result is the artifact's
`scene_from_xr`: XR `local-floor` metres -> scene units, with the XR origin on the floor under the first
training camera.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

HANDHELD_HEIGHT_M = 1.5
MAX_TILT_DEG = 15.0  # a floor tilted further than this from the cameras' up is not taken for the floor


@dataclass
class Floor:
    normal: np.ndarray  # unit, scene units, pointing up (towards the cameras)
    offset: float  # the plane is {x : x . normal = offset}
    inliers: int
    tilt_deg: float  # between the floor's normal and the cameras' mean up


def height_above(floor: Floor, x: np.ndarray) -> np.ndarray:
    return x @ floor.normal - floor.offset


def rotation_to(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation taking unit vector a to unit vector b."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    v, c = np.cross(a, b), float(np.dot(a, b))
    if c < -1 + 1e-9:  # opposite: rotate pi about any axis perpendicular to a
        axis = np.cross(a, [1, 0, 0] if abs(a[0]) < 0.9 else [0, 1, 0])
        axis /= np.linalg.norm(axis)
        return 2 * np.outer(axis, axis) - np.eye(3)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1 + c)


def fit_plane(pts: np.ndarray) -> tuple[np.ndarray, float]:
    centre = pts.mean(0)
    normal = np.linalg.svd(pts - centre)[2][-1]
    normal = normal if normal[1] >= 0 else -normal
    return normal, float(centre @ normal)


def find_floor(points: np.ndarray, cams: np.ndarray) -> Floor | None:
    """The floor among the sparse points (scene units, +y roughly gravity: normalise_sfm turned the cameras'
    mean up there), or None if there is none."""
    if len(points) < 50:
        return None
    size = float(np.linalg.norm(np.percentile(points, 98, 0) - np.percentile(points, 2, 0)))
    tol = 0.004 * size
    below = points[points[:, 1] < cams[:, 1].min() - 2 * tol]
    if len(below) < 30:
        return None
    # Heights of the points below every camera: each horizontal plane is a peak; the floor is the lowest
    # peak holding at least a third of the largest one.
    hb = below[:, 1]
    bins = np.arange(hb.min() - tol, hb.max() + 2 * tol, tol)
    counts, edges = np.histogram(hb, bins)
    counts = np.convolve(counts, [1, 1, 1], "same")
    peak = next((i for i in range(len(counts)) if counts[i] >= counts.max() / 3 and counts[i] >= 20
                 and counts[i] >= counts[max(i - 1, 0) : i + 2].max()), None)
    if peak is None:
        return None
    near = below[np.abs(hb - (edges[peak] + edges[peak + 1]) / 2) < 3 * tol]
    normal, offset = fit_plane(near)
    for _ in range(3):  # refit on the points close to the plane (robust to a table leg's foot)
        close = near[np.abs(near @ normal - offset) < tol]
        if len(close) < 10:
            break
        normal, offset = fit_plane(close)
    tilt = float(np.degrees(np.arccos(np.clip(normal[1], -1, 1))))
    if tilt > MAX_TILT_DEG:
        return None
    return Floor(normal, offset, int(np.sum(np.abs(points @ normal - offset) < tol)), tilt)


def scene_from_xr(floor: Floor, first_camera: np.ndarray, metres_per_unit: float) -> np.ndarray:
    """XR local-floor metres -> scene units: y along the floor's normal, origin on the floor under the
    first camera, -z towards where that camera looks (its view direction along the floor)."""
    y = floor.normal
    fwd = -first_camera[:3, 2]
    fwd = fwd - (fwd @ y) * y
    if np.linalg.norm(fwd) < 1e-6:  # looking straight down: any heading will do
        fwd = np.cross(y, [1.0, 0.0, 0.0])
    z = -fwd / np.linalg.norm(fwd)
    x = np.cross(y, z)
    origin = first_camera[:3, 3] - height_above(floor, first_camera[:3, 3]) * y
    m = np.eye(4)
    m[:3, :3] = np.stack([x, y, z], 1) / metres_per_unit
    m[:3, 3] = origin
    return m


def align(points: np.ndarray, c2ws: np.ndarray, camera_height_m: float | None, log) -> tuple[np.ndarray, dict]:
    """scene_from_xr for an SfM scene (identity, with a warning, when no floor is found), and what it was found
    from (the manifest keeps it, so `instantxr align` can correct the scale later without SfM)."""
    cams = c2ws[:, :3, 3]
    floor = find_floor(points, cams)
    if floor is None:
        log("warning: no floor found under the cameras: the scene keeps its own units and frame "
            "(scene_from_xr = identity; `instantxr align --metres-per-unit` sets the scale by hand)")
        return np.eye(4), {}
    heights = height_above(floor, cams)
    told = camera_height_m is not None
    metres = camera_height_m if told else HANDHELD_HEIGHT_M
    metres_per_unit = metres / float(np.median(heights))
    log(f"floor: {floor.inliers} points, {floor.tilt_deg:.1f} deg from the cameras' mean up; scale: cameras "
        f"{'given' if told else 'assumed (a handheld capture; --camera-height to say)'} {metres:.2f} m above it "
        f"-> 1 scene unit = {metres_per_unit:.3f} m")
    return scene_from_xr(floor, c2ws[0], metres_per_unit), {"camera_height_units": float(np.median(heights))}


# -- corrections (`instantxr align`, a Scene's spec.alignment) -----------------------------------------------
@dataclass
class Correction:
    camera_height: float | None = None  # metres the cameras were held above the floor (needs a found floor)
    metres_per_unit: float | None = None  # the scene's scale, from a known distance
    translation: tuple = (0.0, 0.0, 0.0)  # where the XR origin moves to, in the found XR frame (metres)
    yaw_deg: float = 0.0  # and how far it turns about +y


def corrected(found: np.ndarray, basis: dict, c: Correction) -> np.ndarray:
    """scene_from_xr as found by reconstruct, rescaled and moved as a correction says."""
    m = np.array(found, dtype=np.float64)
    units_per_metre = float(np.cbrt(np.linalg.det(m[:3, :3])))
    if c.camera_height is not None:
        if "camera_height_units" not in basis:
            raise ValueError("no floor was found for this scene, so a camera height cannot set its scale; "
                             "give metres per unit instead")
        units_per_metre = basis["camera_height_units"] / c.camera_height
    if c.metres_per_unit is not None:
        units_per_metre = 1.0 / c.metres_per_unit
    m[:3, :3] *= units_per_metre / float(np.cbrt(np.linalg.det(m[:3, :3])))
    a = np.radians(c.yaw_deg)
    move = np.eye(4)
    move[:3, :3] = [[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]]
    move[:3, 3] = c.translation
    return m @ move
