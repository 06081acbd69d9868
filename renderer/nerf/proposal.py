"""A proposal sampler (mip-NeRF 360, as nerfacto uses it): a small density-only field says where along each ray
the radiance field's few samples go.

Each ray's span is cut into `coarse` equal bins of the march's step coordinate (space.py: uniform in a box,
growing with distance once space is contracted); the proposal's densities there give a histogram of where the
ray's light ends, and `fine` intervals are drawn from it by inverse transform sampling, so the radiance field
is evaluated only around what the ray meets. The proposal learns from the radiance field alone: its weight over
each fine interval must bound the field's (the interlevel loss), which pulls it up where the field is dense and
lets it be anything where light never gets.

Every ray costs exactly `fine` field samples (plus `coarse` proposal samples, a fraction of one each): an
occupancy grid's cost instead follows the scene. bench-proposal measures which is fewer where.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from . import kernels, space, triton_kernels
from . import render as rendering  # the module, not its names: render.render_infer dispatches back here
from .field import FieldConfig, HashGrid, TruncExp

MAX_COARSE, MAX_FINE = 1024, 256  # as csrc/proposal_cpu.cpp allows


@dataclass
class ProposalConfig:
    coarse: int = 64  # proposal samples per ray (equal bins of the step coordinate); 32: fox -0.7 dB
    fine: int = 16  # radiance-field samples per ray, drawn from the proposal's weights
    levels: int = 5  # the proposal's hash grid: coarse levels only (it needs where, not what)
    max_res: int = 128
    hidden: int = 16
    weight: float = 1.0  # of the interlevel loss
    # Training draws the field's samples from the proposal's weights raised to a power that rises from 0
    # (evenly along the ray) to 1 over these steps (nerfacto's annealing): a proposal that is wrong early,
    # before the field has a surface to teach it, would otherwise keep the field's samples where it is wrong.
    anneal_steps: int = 1000

    def __post_init__(self):
        # A model file's sizes, bounded before anything is allocated by them: the fused kernel keeps a ray's bins
        # and the encoding on its stack.
        for name, lo, hi in (("coarse", 1, MAX_COARSE), ("fine", 1, MAX_FINE), ("levels", 1, 16),
                             ("max_res", 16, 4096), ("hidden", 1, 128), ("anneal_steps", 0, 10**7)):
            v = getattr(self, name)
            if type(v) is not int or not lo <= v <= hi:
                raise ValueError(f"proposal {name} {v!r} must be a whole number in [{lo}, {hi}]")


class ProposalNet(nn.Module):
    """Density only: a coarse hash grid and one hidden layer."""

    def __init__(self, aabb: Tensor, contract: bool, cfg: ProposalConfig):
        super().__init__()
        self.cfg, self.contract = cfg, contract
        self.register_buffer("aabb", torch.as_tensor(aabb, dtype=torch.float32).reshape(2, 3))
        self.grid = HashGrid(FieldConfig(levels=cfg.levels, max_res=cfg.max_res, log2_table=15))
        self.mlp = nn.Sequential(nn.Linear(self.grid.out_dim, cfg.hidden), nn.ReLU(), nn.Linear(cfg.hidden, 1))

    def density(self, x: Tensor) -> Tensor:
        """x [n, 3] world -> sigma [n]"""
        log_density = self.mlp(self.grid(space.to_unit(x, self.aabb, self.contract)))[:, 0]
        return TruncExp.apply(log_density.float() - 1.0) * space.inside(x, self.aabb, self.contract)

    def state(self) -> dict:
        """What model.pt keeps of it ("proposal")."""
        return {"config": dataclasses.asdict(self.cfg), "contract": self.contract,
                "weights": {k: v.cpu() for k, v in self.state_dict().items()}}

    @classmethod
    def from_state(cls, s: dict) -> ProposalNet:
        if not (isinstance(s, dict) and isinstance(s.get("weights"), dict) and isinstance(s.get("config"), dict)):
            raise ValueError("not a proposal network's state (config, contract, weights)")
        net = cls(s["weights"]["aabb"], bool(s["contract"]), ProposalConfig(**s["config"]))
        net.load_state_dict(s["weights"])
        return net.eval()


def weights_of(sigma: Tensor, t_edges: Tensor) -> Tensor:
    """sigma [n, k] over intervals with edges t_edges [n, k + 1] -> weights [n, k] (w = T * alpha)."""
    tau = (sigma * (t_edges[:, 1:] - t_edges[:, :-1])).clamp(0, 30)
    trans = torch.exp(-torch.cumsum(torch.cat([torch.zeros_like(tau[:, :1]), tau[:, :-1]], 1), 1))
    return trans * (1 - torch.exp(-tau))


def sample_edges(s_edges: Tensor, weights: Tensor, n: int, jitter: Tensor | None) -> Tensor:
    """n intervals (n + 1 sorted edges) of the step coordinate drawn from piecewise-constant weights over bins
    with edges s_edges [r, k + 1]; jitter [r] in [0, 1) shifts the draws in training (None: evenly spaced)."""
    pdf = weights + 1e-4 * weights.sum(1, keepdim=True).clamp(min=1e-4)  # never a zero-width ray
    cdf = torch.cat([torch.zeros_like(pdf[:, :1]), torch.cumsum(pdf, 1)], 1)
    cdf = cdf / cdf[:, -1:]
    u = torch.linspace(0, 1, n + 1, device=weights.device).expand(weights.shape[0], n + 1).contiguous()
    if jitter is not None:
        u[:, 1:-1] = (u[:, 1:-1] + (jitter[:, None] - 0.5) / n).clamp(0, 1)
    i = torch.searchsorted(cdf, u, right=True).clamp(1, cdf.shape[1] - 1)
    c0, c1 = cdf.gather(1, i - 1), cdf.gather(1, i)
    s0, s1 = s_edges.gather(1, i - 1), s_edges.gather(1, i)
    return s0 + (u - c0) / (c1 - c0).clamp(min=1e-12) * (s1 - s0)


def interlevel_loss(s_bins: Tensor, w_prop: Tensor, s_fine: Tensor, w_fine: Tensor) -> Tensor:
    """mip-NeRF 360's L_prop: the proposal's weight over the bins each fine interval overlaps must be at least
    the field's weight in it (the field's weights are a target, without gradient).  -> [r]"""
    w_cum = torch.cat([torch.zeros_like(w_prop[:, :1]), torch.cumsum(w_prop, 1)], 1)
    k = w_prop.shape[1]
    lo = torch.searchsorted(s_bins, s_fine[:, :-1].contiguous(), right=True).clamp(1, k) - 1
    hi = torch.searchsorted(s_bins, s_fine[:, 1:].contiguous(), right=False).clamp(1, k)
    bound = w_cum.gather(1, hi) - w_cum.gather(1, lo)
    w = w_fine.detach()
    return ((w - bound).clamp(min=0).square() / (w + 1e-7)).sum(1)


@dataclass
class Samples:
    x: Tensor  # [r * fine, 3] field sample points
    t_edges: Tensor  # [r, fine + 1]
    s_bins: Tensor  # [r, coarse + 1] the proposal's bins
    w_prop: Tensor  # [r, coarse]
    s_fine: Tensor  # [r, fine + 1]


def anneal(cfg: ProposalConfig, step: int) -> float:
    """The power of the proposal's weights at a training step (1: as they are; mip-NeRF 360's bias curve)."""
    if cfg.anneal_steps <= 0:
        return 1.0
    x, slope = min(step / cfg.anneal_steps, 1.0), 10.0
    return slope * x / ((slope - 1) * x + 1)


def propose(net: ProposalNet, rays_o: Tensor, rays_d: Tensor, near: Tensor, far: Tensor, step: float,
            jitter: Tensor | None, power: float = 1.0) -> Samples:
    """Where each ray's field samples go: the proposal's bins, their weights, and the fine intervals drawn from
    the weights to the given power."""
    grow = space.grows(net.contract)
    r, c = rays_o.shape[0], net.cfg.coarse
    s_far = space.s_at((far - near).clamp(min=0).double(), step, grow)
    s_bins = s_far[:, None] * torch.linspace(0, 1, c + 1, device=rays_o.device, dtype=torch.float64)
    t_bins = near[:, None] + space.tau_at(s_bins, step, grow).float()
    t_mid = 0.5 * (t_bins[:, 1:] + t_bins[:, :-1])
    x = rays_o[:, None, :] + rays_d[:, None, :] * t_mid[..., None]
    w_prop = weights_of(net.density(x.reshape(-1, 3)).reshape(r, c), t_bins)
    s_fine = sample_edges(s_bins.float(), w_prop.detach() ** power, net.cfg.fine, jitter)
    t_edges = near[:, None] + space.tau_at(s_fine.double(), step, grow).float()
    t_fine = 0.5 * (t_edges[:, 1:] + t_edges[:, :-1])
    x_fine = (rays_o[:, None, :] + rays_d[:, None, :] * t_fine[..., None]).reshape(-1, 3)
    return Samples(x_fine, t_edges, s_bins.float(), w_prop, s_fine)


def render(field, net: ProposalNet, rays_o: Tensor, rays_d: Tensor, cfg, bg: Tensor, jitter: Tensor | None = None,
           look: Tensor | None = None, near_gradient: float = 0.0, beyond: float | None = None, bounds=None,
           power: float = 1.0):
    """render_train's counterpart with the proposal's samples (differentiable; no grad in inference by the
    caller). bounds: each ray's (near, far), else through the box; power: anneal's. -> (RayBundle, interlevel
    loss [r]); the bundle's n_samples counts the field's samples."""
    r, f = rays_o.shape[0], net.cfg.fine
    near, far = bounds or rendering.ray_bounds(field, rays_o, rays_d, cfg)
    smp = propose(net, rays_o, rays_d, near, far, rendering.step_size(field.aabb, cfg), jitter, power)
    rep = lambda v: None if v is None else v.repeat_interleave(f, 0)  # noqa: E731
    sigma, rgb = field(smp.x, rep(rays_d), rep(look))
    t_mid = 0.5 * (smp.t_edges[:, 1:] + smp.t_edges[:, :-1])
    if near_gradient > 0:
        scale = (t_mid.reshape(-1) / near_gradient).square().clamp(max=1.0)
        sigma, rgb = rendering.ScaleGradient.apply(sigma, scale), rendering.ScaleGradient.apply(rgb, scale)
    w = weights_of(sigma.reshape(r, f), smp.t_edges)
    opacity = w.sum(1)
    colour = (w[..., None] * rgb.reshape(r, f, 3)).sum(1) + (1 - opacity[:, None]) * bg
    depth = (w * t_mid).sum(1) / opacity.clamp(min=1e-6)
    far_opacity = None if beyond is None else (w * (t_mid > beyond)).sum(1)
    hits = int((far > near).sum())  # a ray that misses the box costs nothing once rays are culled
    bundle = rendering.RayBundle(colour, opacity, depth, hits * f, opacity_beyond=far_opacity, marched=hits * f)
    return bundle, interlevel_loss(smp.s_bins, smp.w_prop, smp.s_fine, w)


@torch.no_grad()
def render_infer(field, net: ProposalNet, rays_o: Tensor, rays_d: Tensor, cfg, bg: Tensor,
                 t_max: Tensor | None = None):
    """render.render_infer with the proposal's samples: the fused C++ kernel on CPU; on CUDA the proposal in
    torch and the field in the fused Triton kernel (where the field fits it); else torch, in chunks of rays.
    Rays that miss a bounded scene's box are not sampled; t_max [n] ends each ray there (an asset's surface):
    the proposal places the field's samples in front of it."""
    n = rays_o.shape[0]
    near, far = rendering.ray_bounds(field, rays_o, rays_d, cfg)
    if t_max is not None:
        far = torch.minimum(far, t_max)
    bg = bg.float().expand(n, 3)
    if kernels.fused_available(rays_o) and not torch.is_autocast_enabled("cpu"):
        return _render_fused(field, net, rays_o, rays_d, near, far, cfg, bg)
    triton = cfg.triton and rays_o.is_cuda and kernels.enabled() and triton_kernels.available(rays_o) and \
        triton_kernels.supported(field)
    rgb, opacity, depth = bg.clone(), torch.zeros(n, device=rays_o.device), torch.zeros(n, device=rays_o.device)
    live = (far > near).nonzero()[:, 0]
    samples = 0
    for i in range(0, live.numel(), cfg.chunk):
        j = live[i : i + cfg.chunk]
        if triton:
            out = _render_triton(field, net, rays_o[j], rays_d[j], near[j], far[j], cfg, bg[j])
        else:
            out, _ = render(field, net, rays_o[j], rays_d[j], cfg, bg[j], bounds=(near[j], far[j]))
        rgb[j], opacity[j], depth[j], samples = out.rgb, out.opacity, out.depth, samples + out.n_samples
    return rendering.RayBundle(rgb, opacity, depth, samples)


def _render_triton(field, net: ProposalNet, rays_o, rays_d, near, far, cfg, bg):
    smp = propose(net, rays_o, rays_d, near, far, rendering.step_size(field.aabb, cfg), None)
    rgb, opacity, depth, samples = triton_kernels.shade_intervals(field, rays_o, rays_d, smp.t_edges,
                                                                  cfg.min_transmittance)
    return rendering.RayBundle(rgb + (1 - opacity[:, None]) * bg, opacity, depth, int(samples.sum()))


def _render_fused(field, net: ProposalNet, rays_o, rays_d, near, far, cfg, bg):
    g, pg = field.grid, net.grid
    rgb, opacity, depth, samples = kernels.cpu_ext().render_proposal(
        rays_o.contiguous(), rays_d.contiguous(), near.contiguous(), far.contiguous(), field.aabb,
        field.cfg.contract, rendering.step_size(field.aabb, cfg), space.grows(field.cfg.contract),
        pg.table.detach().contiguous(), pg.res, pg.dense, 2**pg.cfg.log2_table, kernels.fused_mlp(*net.mlp),
        net.cfg.coarse, net.cfg.fine, g.table.detach().contiguous(), g.res, g.dense, 2**g.cfg.log2_table,
        kernels.fused_mlp(*field.density_mlp, *field.colour_mlp), cfg.min_transmittance)
    return rendering.RayBundle(rgb + (1 - opacity[:, None]) * bg, opacity, depth, int(samples.sum()))
