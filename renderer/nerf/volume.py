"""Volume rendering on packed samples (nerfacc style): pure functions of tensors.

Samples of all rays are stored flat, sorted by ray: ray_idx [m] (non-decreasing),
t_starts / t_ends [m] along unit directions. Weights are w_i = T_i * alpha_i with
alpha_i = 1 - exp(-sigma_i * dt_i) and T_i = exp(-sum_{j<i} sigma_j * dt_j).
"""

from __future__ import annotations

import torch
from torch import Tensor

TAU_MAX = 30.0  # optical depth of one sample beyond which alpha == 1 in fp32 anyway


def ray_aabb(rays_o: Tensor, rays_d: Tensor, aabb: Tensor, near_min: float = 0.0):
    """Entry and exit distance of each ray in the box.  [n, 3], [n, 3], [2, 3] -> [n], [n]

    Rays parallel to a face use +-inf slab bounds; a ray that misses gets near = far.
    """
    safe_d = torch.where(rays_d.abs() < 1e-12, torch.full_like(rays_d, 1e-12), rays_d)
    inv = 1.0 / safe_d
    t0, t1 = (aabb[0] - rays_o) * inv, (aabb[1] - rays_o) * inv
    near = torch.minimum(t0, t1).amax(-1).clamp(min=near_min)
    far = torch.maximum(t0, t1).amin(-1)
    far = torch.maximum(far, near)
    return near, far


def exclusive_cumsum_packed(x: Tensor, ray_idx: Tensor) -> Tensor:
    """sum_{j<i, same ray} x_j for packed samples.  [m] -> [m]

    Accumulated in float64: one global cumsum over millions of samples would
    otherwise lose the few bits that separate neighbouring samples of late rays.
    """
    if x.numel() == 0:
        return x
    cs = torch.cumsum(x.double(), 0)
    excl = cs - x.double()
    first = torch.ones_like(ray_idx, dtype=torch.bool)
    first[1:] = ray_idx[1:] != ray_idx[:-1]
    base = excl[first][torch.cumsum(first.long(), 0) - 1]
    return (excl - base).to(x.dtype)


def render_weight_from_density(t_starts: Tensor, t_ends: Tensor, sigmas: Tensor, ray_idx: Tensor):
    """weights [m] in [0, 1] and transmittance before each sample [m]."""
    tau = (sigmas * (t_ends - t_starts)).clamp(0.0, TAU_MAX)
    trans = torch.exp(-exclusive_cumsum_packed(tau, ray_idx))
    alpha = 1.0 - torch.exp(-tau)
    return trans * alpha, trans


def accumulate(weights: Tensor, values: Tensor | None, ray_idx: Tensor, n_rays: int) -> Tensor:
    """Per-ray sum of weights * values.  values [m, c] or None (opacity) -> [n, c] or [n]"""
    if values is None:
        return torch.zeros(n_rays, dtype=weights.dtype, device=weights.device).index_add_(0, ray_idx, weights)
    out = torch.zeros(n_rays, values.shape[-1], dtype=values.dtype, device=values.device)
    return out.index_add_(0, ray_idx, weights[:, None] * values)


def march(rays_o: Tensor, rays_d: Tensor, near: Tensor, far: Tensor, step: float, occupied,
          first_step: Tensor | None = None, n_steps: int = 1024, jitter: Tensor | None = None):
    """Candidate samples at a fixed step along each ray, kept where `occupied(x)` says so.

    first_step [n] (long): index of each ray's first step (to march in rounds).
    jitter [n]: offset in [0, 1) of the sample grid (training), else 0.5 (centres).
    Returns ray_idx [m], t_starts [m], t_ends [m] sorted by ray.
    """
    k = torch.arange(n_steps, device=rays_o.device)
    k0 = first_step[:, None] if first_step is not None else 0
    off = (jitter[:, None] if jitter is not None else 0.5)
    t_mid = near[:, None] + (k0 + k[None, :] + off) * step  # [n, s]
    valid = t_mid < far[:, None]
    x = rays_o[:, None, :] + rays_d[:, None, :] * t_mid[..., None]
    keep = valid.clone()
    keep[valid] = occupied(x[valid])
    ray_idx, col = keep.nonzero(as_tuple=True)
    t = t_mid[ray_idx, col]
    t_starts = torch.maximum(t - 0.5 * step, near[ray_idx])
    t_ends = torch.minimum(t + 0.5 * step, far[ray_idx])
    return ray_idx, t_starts, t_ends
