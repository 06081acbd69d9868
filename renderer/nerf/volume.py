"""Volume rendering on packed samples (nerfacc style): pure functions of tensors.

Samples of all rays are stored flat, sorted by ray: ray_idx [m] (non-decreasing),
t_starts / t_ends [m] along unit directions. Weights are w_i = T_i * alpha_i with
alpha_i = 1 - exp(-sigma_i * dt_i) and T_i = exp(-sum_{j<i} sigma_j * dt_j).
"""

from __future__ import annotations

import torch
from torch import Tensor

from . import kernels, space

TAU_MAX = 30.0  # optical depth of one sample beyond which alpha == 1 in fp32 anyway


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


def march(rays_o: Tensor, rays_d: Tensor, near: Tensor, far: Tensor, step: float, occupied: Tensor,
          aabb: Tensor, offset: Tensor, k_start: Tensor, max_samples: int, contract: bool = False):
    """The first `max_samples` occupied steps of each ray from step k_start on.

    Steps sit at t_k = near + tau(k + offset), space.py's step rule (uniform steps of `step`, growing with
    distance once space is contracted); `occupied` is a bool grid [res^3] over space.to_unit (x-major).
    offset [n] in [0, 1): jitter in training, 0.5 otherwise. Returns ray_idx [m], t_starts [m], t_ends [m]
    (sorted by ray; each sample stands for the interval half a step either side) and k_next [n], the step
    each ray resumes from (past `far` once it has left the box).
    """
    grow = space.grows(contract)
    if kernels.fused_available(rays_o):
        ray_idx, k, k_next = kernels.cpu_ext().march(
            rays_o.contiguous(), rays_d.contiguous(), near.contiguous(), far.contiguous(), occupied.contiguous(),
            aabb, contract, step, grow, offset.float().contiguous(), k_start.contiguous(), max_samples)
    else:
        ray_idx, k, k_next = march_reference(rays_o, rays_d, near, far, step, occupied, aabb, offset, k_start,
                                             max_samples, contract)
    s, n0, n1 = k + offset[ray_idx].double(), near[ray_idx], far[ray_idx]
    t_starts = torch.maximum(n0 + space.tau_at(s - 0.5, step, grow).float(), n0)
    t_ends = torch.minimum(n0 + space.tau_at(s + 0.5, step, grow).float(), n1)
    return ray_idx, t_starts, t_ends, k_next


def march_reference(rays_o, rays_d, near, far, step, occupied, aabb, offset, k_start, max_samples,
                    contract: bool = False):
    """Plain torch march (GPU path, and the kernel's specification): every step is a
    candidate, the occupied ones are kept, the first max_samples of each ray taken."""
    n, dev = rays_o.shape[0], rays_o.device
    res = round(occupied.numel() ** (1 / 3))
    grow = space.grows(contract)
    k_past = (space.s_at((far - near).double(), step, grow) - offset).ceil().long()  # first step at or past far
    n_steps = int((k_past - k_start).max().clamp(min=0).item()) + 1 if n else 0
    k = k_start[:, None] + torch.arange(n_steps, device=dev)[None, :]  # [n, s]
    t = near[:, None] + space.tau_at(k + offset[:, None].double(), step, grow).float()
    valid = t < far[:, None]
    x = rays_o[:, None, :] + rays_d[:, None, :] * t[..., None]
    u = space.to_unit(x, aabb, contract)
    c = (u * res).long().clamp(0, res - 1)
    inside = ((u >= 0) & (u <= 1)).all(-1)
    keep = valid & inside & occupied[(c[..., 0] * res + c[..., 1]) * res + c[..., 2]]
    keep &= torch.cumsum(keep.long(), 1) <= max_samples
    ray_idx, col = keep.nonzero(as_tuple=True)
    # Resume after the last sample taken when the ray hit its quota, else past the box.
    full = keep.sum(1) >= max_samples
    last = torch.where(keep, torch.arange(n_steps, device=dev)[None, :], -1).amax(1) if n_steps else k_start
    k_next = torch.where(full, k_start + last + 1, torch.maximum(k_past, k_start))
    return ray_idx, k[ray_idx, col], k_next


def distortion_loss(weights: Tensor, t_mid: Tensor, dt: Tensor, ray_idx: Tensor, n_rays: int) -> Tensor:
    """mip-NeRF 360's distortion loss per ray, in O(m) with per-ray prefix sums.  -> [n]

    sum_ij w_i w_j |t_i - t_j| + 1/3 sum_i w_i^2 dt_i: small when each ray's weight is
    concentrated in one short interval, which removes fog and floaters.
    """
    w_before = exclusive_cumsum_packed(weights, ray_idx)
    wt_before = exclusive_cumsum_packed(weights * t_mid, ray_idx)
    pair = 2 * weights * (t_mid * w_before - wt_before)
    uni = weights**2 * dt / 3
    return torch.zeros(n_rays, dtype=weights.dtype, device=weights.device).index_add_(0, ray_idx, pair + uni)
