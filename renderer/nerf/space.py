"""Where the field lives: the scene box, and for unbounded scenes all space beyond it, contracted.

A bounded scene (an object, a closed room) is its box: outside it nothing is sampled. An unbounded one (a
real capture, whose photos see walls, trees and sky far past the cameras) keeps the box at full resolution
and squeezes everything outside into a shell around it, mip-NeRF 360's contraction with nerfacto's L-inf
norm (so the box stays a box): with n the point in box coordinates ([-1, 1]^3 inside),

    contract(n) = n                          where |n|_inf <= 1
                  (2 - 1/|n|_inf) n/|n|_inf  elsewhere          (all of space -> [-2, 2]^3)

The hash grid and the occupancy grid both see the contracted cube, mapped to [0, 1]^3; the box is its middle
half. Marching steps are uniform near the camera and then grow in proportion to distance (instant-ngp's
cone stepping), which samples the shell at about its resolution: a step coordinate s gives the distance
past the near plane

    tau(s) = s dt                         s <= S
             S dt exp(s/S - 1)            s >  S   (continuous with its slope at S: steps grow by 1/S each)

Every function works on numpy arrays and torch tensors alike (the ONNX renderer is numpy only).
"""

from __future__ import annotations

import math

import numpy as np

from ..camera import _xp, ray_aabb

FAR_DIAGONALS = 32.0  # an unbounded scene's far plane, in box diagonals (contracted radius 2 - 1/64)
GROWTH_AFTER = 256  # S: uniform steps from the near plane before steps grow (1/256 per step, instant-ngp's cone)


def _box_coords(x, aabb):
    centre, half = (aabb[0] + aabb[1]) / 2, (aabb[1] - aabb[0]) / 2
    return (x - centre) / half


def to_unit(x, aabb, contract: bool):
    """World points [n, 3] -> [0, 1]^3: the box itself, or (contract) all space with the box in the middle."""
    if not contract:
        return (x - aabb[0]) / (aabb[1] - aabb[0])
    xp = _xp(x)
    n = _box_coords(x, aabb)
    m = xp.abs(n).max(-1, keepdims=True) if xp is np else n.abs().amax(-1, keepdim=True)
    m_safe = xp.maximum(m, xp.ones_like(m))
    c = xp.where(m > 1, (2 - 1 / m_safe) * n / m_safe, n)
    return (c + 2) / 4


def from_unit(u, aabb, contract: bool, max_radius: float = 1e4):
    """to_unit's inverse (points of the shell's outermost cells come back at most max_radius boxes out)."""
    if not contract:
        return aabb[0] + u * (aabb[1] - aabb[0])
    xp = _xp(u)
    c = 4 * u - 2
    mc = xp.abs(c).max(-1, keepdims=True) if xp is np else c.abs().amax(-1, keepdim=True)
    mc_safe = xp.clip(mc, 1, 2 - 1 / max_radius) if xp is np else mc.clamp(1, 2 - 1 / max_radius)
    n = xp.where(mc > 1, c / mc_safe / (2 - mc_safe), c)
    centre, half = (aabb[0] + aabb[1]) / 2, (aabb[1] - aabb[0]) / 2
    return centre + n * half


def inside(x, aabb, contract: bool):
    """Where the field has density: its box, or everywhere once space is contracted."""
    xp = _xp(x)
    if contract:
        return xp.ones_like(x[..., 0], dtype=bool) if xp is np else x.new_ones(x.shape[:-1], dtype=bool)
    return ((x >= aabb[0]) & (x <= aabb[1])).all(-1)


def grows(contract: bool) -> float:
    """S of the step rule: steps grow after it in an unbounded scene, never in a bounded one."""
    return float(GROWTH_AFTER) if contract else math.inf


def tau_at(s, dt: float, grow_after: float):
    """Distance past the near plane of step coordinate s (the step rule above)."""
    if math.isinf(grow_after):
        return s * dt
    xp = _xp(s)
    knee = grow_after * dt
    s_far = xp.maximum(s, xp.full_like(s, grow_after)) if xp is np else s.clamp(min=grow_after)
    return xp.where(s <= grow_after, s * dt, knee * xp.exp(s_far / grow_after - 1))


def s_at(tau, dt: float, grow_after: float):
    """tau_at's inverse: the step coordinate at distance tau past the near plane."""
    if math.isinf(grow_after):
        return tau / dt
    xp = _xp(tau)
    knee = grow_after * dt
    t_far = xp.maximum(tau, xp.full_like(tau, knee)) if xp is np else tau.clamp(min=knee)
    return xp.where(tau <= knee, tau / dt, grow_after * (1 + xp.log(t_far / knee)))


def ray_bounds(o, d, aabb, near: float, contract: bool):
    """near, far [n] of each ray, numpy or torch: through the box, or (contract) from the near plane to the far
    plane."""
    if not contract:
        return ray_aabb(o, d, aabb, near)
    xp = _xp(o)
    first = xp.full_like(o[..., 0], near)
    return first, xp.full_like(first, far_plane(aabb))


def far_plane(aabb) -> float:
    """How far an unbounded scene's rays go: FAR_DIAGONALS box diagonals."""
    lo, hi = (np.asarray(a, dtype=np.float64) for a in (aabb[0].tolist(), aabb[1].tolist()))
    return FAR_DIAGONALS * float(np.linalg.norm(hi - lo))
