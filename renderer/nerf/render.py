"""Rendering rays through the field: training (one pass, differentiable) and
inference (marching in rounds so rays that are already opaque stop early)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from ..camera import Tile, tile_rays
from . import kernels, proposal, space, triton_kernels
from .field import RadianceField
from .occupancy import OccupancyGrid
from .volume import accumulate, distortion_loss, march, render_weight_from_density


@dataclass
class RenderConfig:
    n_steps: int = 512  # marching steps across the box diagonal (sets the step size)
    round_samples: int = 16  # inference: occupied samples per ray per round, then opaque rays are dropped
    min_transmittance: float = 1e-4  # inference: a ray this opaque is finished (early termination)
    near: float = 0.05  # no sample closer than this to the camera (scene units)
    chunk: int = 1 << 14  # inference: rays per batch (bounds memory)
    triton: bool = True  # inference on CUDA: the fused Triton kernels (triton_kernels.py) where the field fits them
    train_early_stop: bool | None = None  # training: render only what light reaches (visible_samples); None:
    # when space is contracted (an unbounded scene's rays are long and mostly behind some surface)


@dataclass
class RayBundle:
    rgb: Tensor  # [n, 3] composited over the background
    opacity: Tensor  # [n]
    depth: Tensor  # [n] expected distance along the ray given a hit
    n_samples: int  # field evaluations spent
    distortion: Tensor | None = None  # [n] training only: mip-NeRF 360 distortion of the weights
    marched: int = 0  # training: samples marched, of which n_samples were visible and rendered
    opacity_beyond: Tensor | None = None  # [n] training only: the opacity of what lies past `beyond` of the camera


def step_size(aabb: Tensor, cfg: RenderConfig) -> float:
    """The uniform step: the box diagonal over n_steps (an unbounded scene's steps grow from it)."""
    return float((aabb[1] - aabb[0]).norm()) / cfg.n_steps


def ray_bounds(field: RadianceField, rays_o: Tensor, rays_d: Tensor, cfg: RenderConfig):
    """near, far [n] of each ray: through the box, or (contracted) from the near plane to the far plane."""
    return space.ray_bounds(rays_o, rays_d, field.aabb, cfg.near, field.cfg.contract)


def max_steps(field: RadianceField, cfg: RenderConfig) -> int:
    """Steps from the near plane to the farthest a ray goes: the most samples one ray can take."""
    if not field.cfg.contract:
        return cfg.n_steps
    far = space.far_plane(field.aabb)
    return int(math.ceil(space.s_at(far, step_size(field.aabb, cfg), space.grows(True)))) + 1


def render_train(field: RadianceField, grid: OccupancyGrid, rays_o: Tensor, rays_d: Tensor,
                 cfg: RenderConfig, bg: Tensor, jitter: Tensor, distortion: bool = False,
                 look: Tensor | None = None, near_gradient: float = 0.0, beyond: float | None = None) -> RayBundle:
    """Differentiable render of a ray batch; samples jittered along each ray (and, if asked,
    the distortion of each ray's weights). look [n, hidden]: each ray's photo's appearance.

    near_gradient r > 0: a sample's gradients are scaled by (t / r)^2 within r of its camera ("Floaters No
    More", Philip & Deschaintre 2023): space just in front of a camera is crossed by all of its rays, so it
    otherwise learns fastest, and learns a screen showing that one photo. beyond: also the opacity of what
    each ray meets past that distance (opacity_beyond)."""
    n = rays_o.shape[0]
    step = step_size(field.aabb, cfg)
    near, far = ray_bounds(field, rays_o, rays_d, cfg)
    k0 = torch.zeros(n, dtype=torch.long, device=rays_o.device)
    ray_idx, t0, t1, _ = march(rays_o, rays_d, near, far, step, grid.occupied, field.aabb, jitter, k0,
                               max_steps(field, cfg), field.cfg.contract)
    marched = int(ray_idx.numel())
    t_mid = 0.5 * (t0 + t1)
    x = rays_o[ray_idx] + rays_d[ray_idx] * t_mid[:, None]
    if field.cfg.contract if cfg.train_early_stop is None else cfg.train_early_stop:
        ray_idx, t0, t1, t_mid, x = visible_samples(field, ray_idx, t0, t1, t_mid, x, cfg.min_transmittance)
    sigma, rgb = field(x, rays_d[ray_idx], None if look is None else look[ray_idx])
    if near_gradient > 0:
        scale = (t_mid / near_gradient).square().clamp(max=1.0)
        sigma, rgb = ScaleGradient.apply(sigma, scale), ScaleGradient.apply(rgb, scale)
    w, _ = render_weight_from_density(t0, t1, sigma, ray_idx)
    opacity = accumulate(w, None, ray_idx, n)
    colour = accumulate(w, rgb, ray_idx, n) + (1 - opacity[:, None]) * bg
    depth = accumulate(w, t_mid[:, None], ray_idx, n)[:, 0] / opacity.clamp(min=1e-6)
    dist = distortion_loss(w, t_mid, t1 - t0, ray_idx, n) if distortion else None
    far = None if beyond is None else accumulate(w * (t_mid > beyond), None, ray_idx, n)
    return RayBundle(colour, opacity, depth, int(ray_idx.numel()), dist, marched, far)


class ScaleGradient(torch.autograd.Function):
    """The identity, with the gradient scaled per sample by `scale` [m] (no gradient to the scale)."""

    @staticmethod
    def forward(ctx, x: Tensor, scale: Tensor) -> Tensor:
        ctx.save_for_backward(scale)
        return x.view_as(x)

    @staticmethod
    def backward(ctx, g: Tensor):
        (scale,) = ctx.saved_tensors
        return g * scale.reshape(-1, *([1] * (g.dim() - 1))).to(g.dtype), None


@torch.no_grad()
def visible_samples(field: RadianceField, ray_idx, t0, t1, t_mid, x, min_transmittance: float):
    """The samples a ray's light reaches (transmittance above min_transmittance by the field as it is now),
    found by a density-only pass without gradients (nerfacc's early stop in training): what lies behind a
    surface costs a quarter of a full sample instead of one, and it gets no gradient either way."""
    sigma = field.density(x)
    _, trans = render_weight_from_density(t0, t1, sigma, ray_idx)
    keep = (trans > min_transmittance).nonzero()[:, 0]
    return ray_idx[keep], t0[keep], t1[keep], t_mid[keep], x[keep]


@torch.no_grad()
def render_infer(field: RadianceField, sampler, rays_o: Tensor, rays_d: Tensor,
                 cfg: RenderConfig, bg: Tensor, t_max: Tensor | None = None) -> RayBundle:
    """Render without gradients. sampler says where along the rays the field is evaluated: an OccupancyGrid,
    a ProposalNet (proposal.render_infer) or None (everywhere). On CPU one fused kernel marches, evaluates
    and composites each ray until it is opaque; on CUDA the fused Triton kernels do it in rounds of samples;
    elsewhere (and for fields the kernels are not written for) torch in chunks of rays and rounds of samples.

    bg is one colour [1, 3] or one per ray [n, 3]. t_max [n] ends each ray there (an asset's
    surface): nothing behind it is sampled, and the ray's remaining transmittance shows bg.
    """
    if isinstance(sampler, proposal.ProposalNet):
        return proposal.render_infer(field, sampler, rays_o, rays_d, cfg, bg, t_max)
    grid: OccupancyGrid | None = sampler
    near, far = ray_bounds(field, rays_o, rays_d, cfg)
    if t_max is not None:
        far = torch.minimum(far, t_max)
    bg = bg.float().expand(rays_o.shape[0], 3)
    if kernels.fused_available(rays_o) and not torch.is_autocast_enabled("cpu"):
        return _render_fused(field, grid, rays_o, rays_d, near, far, cfg, bg)
    if cfg.triton and rays_o.is_cuda and kernels.enabled() and triton_kernels.available(rays_o) and \
            triton_kernels.supported(field):
        return _render_triton(field, grid, rays_o, rays_d, near, far, cfg, bg)
    c = cfg.chunk
    outs = [_render_chunk(field, grid, rays_o[i : i + c], rays_d[i : i + c], near[i : i + c], far[i : i + c],
                          cfg, bg[i : i + c]) for i in range(0, rays_o.shape[0], c)]
    return RayBundle(torch.cat([o.rgb for o in outs]), torch.cat([o.opacity for o in outs]),
                     torch.cat([o.depth for o in outs]), sum(o.n_samples for o in outs))


def occupied_cells(grid: OccupancyGrid | None, field: RadianceField, dev) -> Tensor:
    """The grid's cells, or without one a grid with every cell occupied (4^3: a contracted one needs 4 a side)."""
    if grid is not None:
        return grid.occupied
    return torch.ones(4**3 if field.cfg.contract else 1, dtype=torch.bool, device=dev)


def _render_fused(field, grid, rays_o, rays_d, near, far, cfg: RenderConfig, bg) -> RayBundle:
    step = step_size(field.aabb, cfg)
    occupied = occupied_cells(grid, field, rays_o.device)
    mlp = kernels.fused_mlp(*field.density_mlp, *field.colour_mlp)
    g = field.grid
    rgb, opacity, depth, samples = kernels.cpu_ext().render_rays(
        rays_o.contiguous(), rays_d.contiguous(), near.contiguous(), far.contiguous(), occupied.contiguous(),
        field.aabb, field.cfg.contract, step, space.grows(field.cfg.contract), g.table.detach().contiguous(),
        g.res, g.dense, 2**g.cfg.log2_table, mlp, torch.zeros(3), cfg.min_transmittance)
    return RayBundle(rgb + (1 - opacity[:, None]) * bg, opacity, depth, int(samples.sum()))


def _render_triton(field, grid, rays_o, rays_d, near, far, cfg: RenderConfig, bg) -> RayBundle:
    occupied = occupied_cells(grid, field, rays_o.device)
    rgb, opacity, depth, samples = triton_kernels.render_rays(
        field, occupied, rays_o, rays_d, near, far, step_size(field.aabb, cfg), space.grows(field.cfg.contract),
        cfg.min_transmittance)
    return RayBundle(rgb + (1 - opacity[:, None]) * bg, opacity, depth, int(samples.sum()))


def _render_chunk(field, grid, rays_o, rays_d, near, far, cfg: RenderConfig, bg) -> RayBundle:
    n, dev = rays_o.shape[0], rays_o.device
    step = step_size(field.aabb, cfg)
    occupied = occupied_cells(grid, field, dev)
    offset = torch.full((n,), 0.5, device=dev)
    trans = torch.ones(n, device=dev)
    colour = torch.zeros(n, 3, device=dev)
    t_sum = torch.zeros(n, device=dev)
    k0 = torch.zeros(n, dtype=torch.long, device=dev)
    alive = (far > near).nonzero()[:, 0]
    n_samples = 0
    while alive.numel():
        o, d = rays_o[alive], rays_d[alive]
        ray_idx, t0, t1, k_next = march(o, d, near[alive], far[alive], step, occupied, field.aabb, offset[alive],
                                        k0[alive], cfg.round_samples, field.cfg.contract)
        if ray_idx.numel():
            t_mid = 0.5 * (t0 + t1)
            sigma, rgb = field(o[ray_idx] + d[ray_idx] * t_mid[:, None], d[ray_idx])
            w, _ = render_weight_from_density(t0, t1, sigma, ray_idx)
            m = alive.numel()
            t_in = trans[alive]
            colour[alive] += t_in[:, None] * accumulate(w, rgb, ray_idx, m)
            t_sum[alive] += t_in * accumulate(w, t_mid[:, None], ray_idx, m)[:, 0]
            # Transmittance after the round: what this round's samples let through.
            trans[alive] = t_in * (1 - accumulate(w, None, ray_idx, m)).clamp(min=0)
            n_samples += int(ray_idx.numel())
        moved = k_next > k0[alive]  # a ray left where it was has no step before far (float32 says otherwise)
        k0[alive] = k_next
        t_next = near[alive] + space.tau_at(k_next + 0.5, step, space.grows(field.cfg.contract))
        alive = alive[(t_next < far[alive]) & (trans[alive] > cfg.min_transmittance) & moved]
    opacity = 1 - trans
    depth = (t_sum / opacity.clamp(min=1e-6)).clamp(min=0)
    depth = torch.minimum(torch.maximum(depth, near), torch.maximum(far, near))
    return RayBundle(colour + trans[:, None] * bg, opacity, depth, n_samples)


def render_view(field, sampler, rcfg: RenderConfig, k, c2w, white_bg: bool = False, tile=None) -> dict:
    """Render one view (or a tile of it) with a sampler (render_infer): rgb [h, w, 3] float, depth [h, w] along
    the axis, opacity."""
    t = tile or Tile.full(k)
    dev = c2w.device
    o, d, axis = tile_rays(k, c2w, tile)
    bg = torch.full((1, 3), 1.0 if white_bg else 0.0, device=dev)
    field.eval()
    out = render_infer(field, sampler, o, d, rcfg, bg)
    return {"rgb": out.rgb.clamp(0, 1).reshape(t.h, t.w, 3), "depth": (out.depth * axis).reshape(t.h, t.w),
            "opacity": out.opacity.reshape(t.h, t.w), "samples": out.n_samples}
