"""The radiance field: a multiresolution hash grid with two small MLPs (instant-ngp).

density MLP: hash features -> (log-density, 15 geometry features)
colour MLP:  (geometry features, spherical harmonics of the view direction) -> RGB
"""

from __future__ import annotations

import math
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import Tensor, nn

from . import kernels, space, triton_kernels


def seed_compile_cache() -> None:
    """A pod starts with an empty torch.compile cache (its /tmp). The renderer image ships one warmed at build
    (INSTANTXR_COMPILE_CACHE_SEED), copied in before the first compile: a training Job would otherwise spend
    its first ~30 s compiling (half of a one-minute budget, measured in the end-to-end run)."""
    seed, cache = os.environ.get("INSTANTXR_COMPILE_CACHE_SEED"), os.environ.get("TORCHINDUCTOR_CACHE_DIR")
    if seed and cache and Path(seed).is_dir() and not Path(cache).exists():
        shutil.copytree(seed, cache)

PRIMES = (1, 2654435761, 805459861)  # instant-ngp's spatial hash
MAX_LOG_DENSITY = 15.0  # exp(15) = 3.3e6: denser than anything opaque needs, finite in fp16 paths


@dataclass
class FieldConfig:
    levels: int = 16  # resolutions of the hash grid
    features: int = 2  # features per level
    log2_table: int = 15  # entries per level = 2**log2_table: 15 fits a CPU's cache (measured best); 19 on GPU
    base_res: int = 16  # coarsest grid resolution
    max_res: int = 1024  # finest grid resolution over the bounding box
    hidden: int = 64  # width of both MLPs
    geo_features: int = 15  # geometry features passed from density to colour MLP
    contract: bool = False  # unbounded scene: all space beyond the box squeezed around it (space.py)


class TruncExp(torch.autograd.Function):
    """exp with a clamped input, and a gradient clamped the same way (no inf at init)."""

    @staticmethod
    def forward(ctx, x):
        x = x.clamp(max=MAX_LOG_DENSITY)
        ctx.save_for_backward(x)
        return torch.exp(x)

    @staticmethod
    def backward(ctx, g):
        (x,) = ctx.saved_tensors
        return g * torch.exp(x.clamp(-15, 15))


class HashGrid(nn.Module):
    """Trilinearly interpolated features from a hash table per level.  x [n, 3] in [0, 1]"""

    def __init__(self, cfg: FieldConfig):
        super().__init__()
        self.cfg = cfg
        growth = math.exp((math.log(cfg.max_res) - math.log(cfg.base_res)) / max(cfg.levels - 1, 1))
        res = [int(math.floor(cfg.base_res * growth**i)) for i in range(cfg.levels)]
        size = 2**cfg.log2_table
        # Coarse levels fit densely in their table: index them without hashing (no collisions).
        dense = [(r + 1) ** 3 <= size for r in res]
        self.register_buffer("res", torch.tensor(res, dtype=torch.int64), persistent=False)
        self.register_buffer("dense", torch.tensor(dense), persistent=False)
        self.register_buffer("offsets", torch.arange(cfg.levels, dtype=torch.int64) * size, persistent=False)
        self.table = nn.Parameter(torch.empty(cfg.levels * size, cfg.features).uniform_(-1e-4, 1e-4))
        corners = torch.tensor([[(c >> 2) & 1, (c >> 1) & 1, c & 1] for c in range(8)], dtype=torch.int64)
        self.register_buffer("corners", corners, persistent=False)  # [8, 3]

    @property
    def out_dim(self) -> int:
        return self.cfg.levels * self.cfg.features

    def forward(self, x: Tensor) -> Tensor:
        x = x.clamp(0.0, 1.0).contiguous()
        if kernels.fused_available(x):
            return kernels.HashEncode.apply(x, self.table, self.res, self.dense, 2**self.cfg.log2_table)
        if x.is_cuda and kernels.enabled() and triton_kernels.available(x):  # forward and backward: training too
            return triton_kernels.hash_encode(x, self.table, self.res, self.dense, 2**self.cfg.log2_table)
        return self.reference(x)

    def reference(self, x: Tensor) -> Tensor:
        """Plain torch: the specification the fused kernels are tested against (and the GPU path)."""
        cfg = self.cfg
        x = x.clamp(0.0, 1.0)
        pos = x[:, None, :] * self.res[None, :, None]  # [n, L, 3]
        # Clamping the cell keeps x = 1 inside the last cell (weight 1 on its far corner).
        cell = pos.floor().long().clamp(max=self.res[None, :, None] - 1).clamp(min=0)
        frac = pos - cell  # [n, L, 3]
        idx = cell[:, :, None, :] + self.corners  # [n, L, 8, 3]
        stride = self.res[:, None] + 1  # [L, 1]
        dense_idx = idx[..., 0] + stride * (idx[..., 1] + stride * idx[..., 2])
        hashed = (idx[..., 0] * PRIMES[0]) ^ (idx[..., 1] * PRIMES[1]) ^ (idx[..., 2] * PRIMES[2])
        size = 2**cfg.log2_table
        flat = torch.where(self.dense[:, None], dense_idx, hashed & (size - 1)) + self.offsets[:, None]
        w = torch.where(self.corners.bool(), frac[:, :, None, :], 1 - frac[:, :, None, :]).prod(-1)  # [n, L, 8]
        feats = self.table[flat.reshape(-1)].view(*flat.shape, cfg.features)  # [n, L, 8, F]
        return (w[..., None] * feats).sum(2).reshape(x.shape[0], -1)


def sh_encoding(d: Tensor) -> Tensor:
    """Real spherical harmonics up to degree 3 (16 values) of unit directions.  [n, 3] -> [n, 16]"""
    x, y, z = d.unbind(-1)
    xx, yy, zz = x * x, y * y, z * z
    return torch.stack(
        [
            torch.full_like(x, 0.28209479177387814),
            -0.48860251190291987 * y, 0.48860251190291987 * z, -0.48860251190291987 * x,
            1.0925484305920792 * x * y, -1.0925484305920792 * y * z,
            0.94617469575755997 * zz - 0.31539156525251999, -1.0925484305920792 * x * z,
            0.54627421529603959 * (xx - yy),
            0.59004358992664352 * y * (-3.0 * xx + yy), 2.8906114426405538 * x * y * z,
            0.45704579946446572 * y * (1.0 - 5.0 * zz), 0.3731763325901154 * z * (5.0 * zz - 3.0),
            0.45704579946446572 * x * (1.0 - 5.0 * zz), 1.4453057213202769 * z * (xx - yy),
            0.59004358992664352 * x * (-xx + 3.0 * yy),
        ],
        dim=-1,
    )


class RadianceField(nn.Module):
    def __init__(self, aabb: Tensor, cfg: FieldConfig | None = None):
        super().__init__()
        self.cfg = cfg = cfg or FieldConfig()
        self.register_buffer("aabb", torch.as_tensor(aabb, dtype=torch.float32).reshape(2, 3))
        self.grid = HashGrid(cfg)
        self.density_mlp = nn.Sequential(
            nn.Linear(self.grid.out_dim, cfg.hidden), nn.ReLU(), nn.Linear(cfg.hidden, 1 + cfg.geo_features)
        )
        self.colour_mlp = nn.Sequential(
            nn.Linear(cfg.geo_features + 16, cfg.hidden), nn.ReLU(),
            nn.Linear(cfg.hidden, cfg.hidden), nn.ReLU(),
            nn.Linear(cfg.hidden, 3),
        )

    def normalise(self, x: Tensor) -> Tensor:
        return space.to_unit(x, self.aabb, self.cfg.contract)

    def compile(self) -> RadianceField:
        """Run the MLP heads through torch.compile (measured on the 2-core CPU, interleaved A/B:
        field forward + backward 29.9 -> 23.6 ms median per 16k samples, 7% less time per training
        sample; compiling costs ~35 s once per machine, seconds from the cache that `make` warms).
        The hash grid stays a fused kernel outside the graph."""
        seed_compile_cache()
        self._heads_impl = torch.compile(self._heads, dynamic=True)
        return self

    def _heads(self, feats: Tensor, d: Tensor, look: Tensor | None = None):
        h = self.density_mlp(feats)
        c = self.colour_mlp[0](torch.cat([h[:, 1:], sh_encoding(d).to(h.dtype)], -1))
        if look is not None:  # a photo's appearance (exposure, white balance), added to the first colour layer
            c = c + look.to(c.dtype)
        rgb = torch.sigmoid(self.colour_mlp[1:](c).float())
        return h[:, 0], rgb

    def _sigma(self, x: Tensor, log_density: Tensor) -> Tensor:
        inside = space.inside(x, self.aabb, self.cfg.contract)
        return TruncExp.apply(log_density.float() - 1.0) * inside  # -1: start nearly transparent

    def density(self, x: Tensor) -> Tensor:
        """x [n, 3] world -> sigma [n] (per scene unit)"""
        return self._sigma(x, self.density_mlp(self.grid(self.normalise(x)))[:, 0])

    def forward(self, x: Tensor, d: Tensor, look: Tensor | None = None):
        """x [n, 3], unit d [n, 3] -> sigma [n], rgb [n, 3] in [0, 1]; look [n, hidden]: training only, the
        appearance of each sample's photo (a trained model has its most typical photo's look in its bias)."""
        heads = self.__dict__.get("_heads_impl", self._heads)
        log_density, rgb = heads(self.grid(self.normalise(x)), d, look)
        return self._sigma(x, log_density), rgb


class Appearance(nn.Module):
    """A learned code per training photo (its exposure and white balance; real photos vary in both), mapped to
    an addition to the colour MLP's first layer, so the field itself stays one for every photo (NeRF-W's
    appearance embedding, as nerfstudio's nerfacto uses it)."""

    def __init__(self, n_views: int, dim: int, hidden: int):
        super().__init__()
        self.codes = nn.Parameter(torch.randn(n_views, dim) * 0.01)
        self.proj = nn.Linear(dim, hidden, bias=False)
        nn.init.zeros_(self.proj.weight)  # no look at first: the field learns what the photos share

    def forward(self, view: Tensor) -> Tensor:
        return self.proj(self.codes[view])

    def typical_look(self) -> Tensor:
        """The look a new view is rendered with: the most typical photo's (a mean would mix dark and bright)."""
        return self.proj(typical(self.codes))


def typical(codes: Tensor) -> Tensor:
    """The code nearest the element-wise median of all codes (the medoid's stand-in)."""
    return codes[(codes - codes.median(0).values).norm(dim=1).argmin()]
