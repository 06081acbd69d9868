"""Where the trained field has surfaces, asked in the headset's metres (XR local-floor: y up, floor at 0).

Two users: an asset dropped onto whatever is below it (a cube onto the table top), and the spot a viewer
starts on (the floor under a training camera, with nothing standing there).
"""

from __future__ import annotations

import numpy as np
import torch

from .artifact import Manifest
from .camera import ray_aabb

HIT = 0.5  # opacity at which a ray has met a surface
STAND_CLEAR = 0.25  # metres: anything higher under a spot (a crate, a sofa seat, a table) is not floor
BODY = 0.2  # metres from the centre of a standing spot to the rays that check it is clear
MAX_STEPS = 4096  # samples per ray at most


def heights_below(field, manifest: Manifest, points_xr: np.ndarray, step_m: float = 0.005) -> np.ndarray:
    """Height (XR metres) of the first surface straight below each point [n, 3]: where the light coming up
    from below is half blocked (the median, not the mean, of the ray's depth: a half-learned table top over the
    floor would otherwise come out between the two). NaN where a ray meets nothing before the box ends."""
    m, scale = manifest.scene_from_xr, manifest.metres_to_scene
    pts = np.asarray(points_xr, dtype=np.float64)
    o = pts @ m[:3, :3].T + m[:3, 3]
    down = m[:3, :3] @ np.array([0.0, -1.0, 0.0])
    down /= np.linalg.norm(down)
    aabb = field.aabb.cpu().numpy().astype(np.float64)
    near, far = ray_aabb(o, np.broadcast_to(down, o.shape), aabb)
    inside = far > near  # a ray that misses the box meets nothing
    if not inside.any():
        return np.full(len(pts), np.nan)
    length = float((far - near)[inside].max())
    dt = max(step_m * scale, length / MAX_STEPS)  # a huge box costs resolution, never memory
    t = near[:, None] + np.arange(int(np.ceil(length / dt)) + 1)[None, :] * dt  # [n, s] scene units
    x = o[:, None, :] + t[..., None] * down  # [n, s, 3]
    with torch.no_grad():
        sigma = field.density(torch.tensor(x.reshape(-1, 3), dtype=torch.float32, device=field.aabb.device))
    sigma = sigma.reshape(t.shape).cpu().numpy() * (t <= far[:, None]) * inside[:, None]
    blocked = 1.0 - np.exp(-np.cumsum(sigma * dt, axis=1))
    hit = blocked >= HIT
    first = hit.argmax(axis=1)
    return np.where(hit.any(axis=1), pts[:, 1] - t[np.arange(len(t)), first] / scale, np.nan)


def clear_to_stand(field, manifest: Manifest, spot_xr: np.ndarray) -> bool:
    """Whether a person fits under spot (XR metres, a camera held there): nothing the field has learned
    stands higher than STAND_CLEAR below it or a body's half-width around it. A ray that meets nothing (the
    floor not learned there) does not count against the spot."""
    x, y, z = spot_xr
    probes = np.array([[x, y, z], [x + BODY, y, z], [x - BODY, y, z], [x, y, z + BODY], [x, y, z - BODY]])
    return not bool(np.any(heights_below(field, manifest, probes) >= STAND_CLEAR))
