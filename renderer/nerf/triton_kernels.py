"""The GPU path as Triton kernels: the hash encoding (forward and backward, for training) and fused inference.

Inference goes in rounds, as render.py's chunked torch path does, but without its [rays x steps] tensors:

1. `_march`: each alive ray steps from where it stopped through the occupancy grid and keeps its next ROUND
   occupied steps (the interval each stands for), nothing else written.
2. `_shade`: for BLOCK rays x ROUND samples at once, the hash encoding (16 levels x 8 corners, gathered),
   the density MLP, spherical harmonics and the colour MLP (tl.dot on [samples, 64] blocks, weights in
   registers and shared memory), then front-to-back compositing along each ray (a cumulative sum of optical
   depth) into its colour, transmittance and depth sums.

Rays that ran out of samples or became opaque leave; the rest go round again. Any batch of rays goes in one
launch per round, both eyes' together when the caller concatenates them. The arithmetic per sample: 16 levels
x 8 corners x 2 features of fp32 gathers (1 KiB: from L2 while the table fits it, 4 MiB at 2^15 entries a
level, not at the 2^19 a GPU run trains with, 64 MiB)
and 2 x (32x64 + 64x16 + 31x64 + 64x64 + 64x3) = 22.5 kFLOP for the MLPs (make bench-gpu prints both).

It runs on CUDA tensors, and on CPU tensors in Triton's interpreter (TRITON_INTERPRET=1), which is how
`make test` checks it against the torch reference on a machine without a GPU.
"""

from __future__ import annotations

import os

import torch

try:
    import triton
    import triton.language as tl
except ImportError:  # triton comes with CUDA torch builds; without it the torch paths run
    triton = None

LEVELS_MAX = 32
ROUND = 16  # samples per ray per round (fixed: the kernel is compiled for it; render.py's round_samples is the
#             torch path's)
BLOCK_RAYS = 16  # rays per _shade program: 256 samples, the M of its tl.dot
HIDDEN = 64


def interpreting() -> bool:
    return os.environ.get("TRITON_INTERPRET") == "1"


def available(x: torch.Tensor) -> bool:
    """Whether these kernels run on x's device: CUDA with Triton, or CPU in the interpreter."""
    return triton is not None and (x.device.type == "cuda" or (interpreting() and x.device.type == "cpu"))


if triton is not None:

    @triton.jit
    def _corner(c: tl.constexpr, c0, c1, c2, f0, f1, f2, res, dense, table_size: tl.constexpr):
        """Table row (within its level) and trilinear weight of corner c of each point's cell."""
        b0, b1, b2 = (c >> 2) & 1, (c >> 1) & 1, c & 1
        i0, i1, i2 = c0 + b0, c1 + b1, c2 + b2
        w = (b0 * f0 + (1 - b0) * (1 - f0)) * (b1 * f1 + (1 - b1) * (1 - f1)) * (b2 * f2 + (1 - b2) * (1 - f2))
        stride = res + 1
        dense_idx = i0 + stride * (i1 + stride * i2)
        hashed = (i0 * 1) ^ (i1 * 2654435761) ^ (i2 * 805459861)
        return tl.where(dense, dense_idx, hashed & (table_size - 1)), w

    @triton.jit
    def _cell(x, res):
        """A coordinate in [0, 1] at a level's resolution: its cell (clamped so 1 stays in the last) and frac."""
        p = tl.minimum(tl.maximum(x, 0.0), 1.0) * res.to(tl.float32)
        c = tl.minimum(tl.maximum(tl.floor(p), 0.0), (res - 1).to(tl.float32))
        return c.to(tl.int64), p - c

    @triton.jit
    def _cells(x_ptr, offs, m, res):
        """Each point's cell and fraction along x, y and z at a level's resolution."""
        c0, f0 = _cell(tl.load(x_ptr + offs * 3, mask=m, other=0.0), res)
        c1, f1 = _cell(tl.load(x_ptr + offs * 3 + 1, mask=m, other=0.0), res)
        c2, f2 = _cell(tl.load(x_ptr + offs * 3 + 2, mask=m, other=0.0), res)
        return c0, f0, c1, f1, c2, f2

    @triton.jit
    def _hash_fwd(x_ptr, table_ptr, res_ptr, dense_ptr, out_ptr, n, table_size: tl.constexpr,
                  levels: tl.constexpr, F: tl.constexpr, BLOCK: tl.constexpr):
        pid, lvl = tl.program_id(0), tl.program_id(1)
        offs = pid * BLOCK + tl.arange(0, BLOCK)
        m = offs < n
        res = tl.load(res_ptr + lvl)
        dense = tl.load(dense_ptr + lvl) != 0
        c0, f0, c1, f1, c2, f2 = _cells(x_ptr, offs, m, res)
        fs = tl.arange(0, F)
        acc = tl.zeros([BLOCK, F], dtype=tl.float32)
        for c in tl.static_range(8):
            idx, w = _corner(c, c0, c1, c2, f0, f1, f2, res, dense, table_size)
            row = idx + lvl * table_size
            acc += w[:, None] * tl.load(table_ptr + row[:, None] * F + fs[None, :], mask=m[:, None], other=0.0)
        tl.store(out_ptr + offs[:, None] * (levels * F) + lvl * F + fs[None, :], acc, mask=m[:, None])

    @triton.jit
    def _hash_bwd(x_ptr, g_ptr, res_ptr, dense_ptr, grad_ptr, n, table_size: tl.constexpr,
                  levels: tl.constexpr, F: tl.constexpr, BLOCK: tl.constexpr):
        pid, lvl = tl.program_id(0), tl.program_id(1)
        offs = pid * BLOCK + tl.arange(0, BLOCK)
        m = offs < n
        res = tl.load(res_ptr + lvl)
        dense = tl.load(dense_ptr + lvl) != 0
        c0, f0, c1, f1, c2, f2 = _cells(x_ptr, offs, m, res)
        fs = tl.arange(0, F)
        g = tl.load(g_ptr + offs[:, None] * (levels * F) + lvl * F + fs[None, :], mask=m[:, None], other=0.0)
        for c in tl.static_range(8):
            idx, w = _corner(c, c0, c1, c2, f0, f1, f2, res, dense, table_size)
            row = idx + lvl * table_size
            tl.atomic_add(grad_ptr + row[:, None] * F + fs[None, :], w[:, None] * g, mask=m[:, None])

    @triton.jit
    def _tau(s, dt, grow_after, CONTRACT: tl.constexpr):
        """space.tau_at: distance past the near plane of step coordinate s."""
        if CONTRACT:
            return tl.where(s <= grow_after, s * dt, grow_after * dt * tl.exp(tl.maximum(s, grow_after) / grow_after
                                                                             - 1.0))
        else:
            return s * dt

    @triton.jit
    def _unit(x0, x1, x2, lo0, lo1, lo2, hi0, hi1, hi2, CONTRACT: tl.constexpr):
        """space.to_unit: world point -> [0, 1]^3 (the box, or all of space contracted around it)."""
        if CONTRACT:
            n0 = (x0 - (lo0 + hi0) * 0.5) / ((hi0 - lo0) * 0.5)
            n1 = (x1 - (lo1 + hi1) * 0.5) / ((hi1 - lo1) * 0.5)
            n2 = (x2 - (lo2 + hi2) * 0.5) / ((hi2 - lo2) * 0.5)
            mx = tl.maximum(tl.maximum(tl.abs(n0), tl.abs(n1)), tl.abs(n2))
            ms = tl.maximum(mx, 1.0)
            s = tl.where(mx > 1.0, (2.0 - 1.0 / ms) / ms, 1.0)
            return (n0 * s + 2.0) * 0.25, (n1 * s + 2.0) * 0.25, (n2 * s + 2.0) * 0.25
        else:
            return (x0 - lo0) / (hi0 - lo0), (x1 - lo1) / (hi1 - lo1), (x2 - lo2) / (hi2 - lo2)

    @triton.jit
    def _march(alive_ptr, n_alive, o_ptr, d_ptr, near_ptr, far_ptr, k_ptr, occ_ptr, lo_ptr, hi_ptr,
               count_ptr, lo0, lo1, lo2, hi0, hi1, hi2, dt, grow_after, GRES: tl.constexpr,
               CONTRACT: tl.constexpr, R: tl.constexpr, BLOCK: tl.constexpr):
        """render.py's march (march_reference) for the alive rays: their next R occupied steps."""
        offs = tl.program_id(0) * BLOCK + tl.arange(0, BLOCK)
        m = offs < n_alive
        ray = tl.load(alive_ptr + offs, mask=m, other=0)
        o0, o1, o2 = tl.load(o_ptr + ray * 3, mask=m), tl.load(o_ptr + ray * 3 + 1, mask=m), \
            tl.load(o_ptr + ray * 3 + 2, mask=m)
        d0, d1, d2 = tl.load(d_ptr + ray * 3, mask=m), tl.load(d_ptr + ray * 3 + 1, mask=m), \
            tl.load(d_ptr + ray * 3 + 2, mask=m)
        near, far = tl.load(near_ptr + ray, mask=m, other=0.0), tl.load(far_ptr + ray, mask=m, other=0.0)
        k = tl.load(k_ptr + ray, mask=m, other=0)
        count = tl.zeros([BLOCK], dtype=tl.int32)
        active = m & (near + _tau(k.to(tl.float32) + 0.5, dt, grow_after, CONTRACT) < far)
        while tl.max(active.to(tl.int32), 0) > 0:
            kf = k.to(tl.float32)
            t = near + _tau(kf + 0.5, dt, grow_after, CONTRACT)
            u0, u1, u2 = _unit(o0 + d0 * t, o1 + d1 * t, o2 + d2 * t, lo0, lo1, lo2, hi0, hi1, hi2, CONTRACT)
            cube = (u0 >= 0) & (u0 <= 1) & (u1 >= 0) & (u1 <= 1) & (u2 >= 0) & (u2 <= 1)
            g0 = tl.minimum(tl.maximum(u0 * GRES, 0.0), GRES - 1.0).to(tl.int32)
            g1 = tl.minimum(tl.maximum(u1 * GRES, 0.0), GRES - 1.0).to(tl.int32)
            g2 = tl.minimum(tl.maximum(u2 * GRES, 0.0), GRES - 1.0).to(tl.int32)
            occ = tl.load(occ_ptr + (g0 * GRES + g1) * GRES + g2, mask=active & cube, other=0)
            take = active & cube & (occ != 0)
            t0 = tl.maximum(near + _tau(kf, dt, grow_after, CONTRACT), near)
            t1 = tl.minimum(near + _tau(kf + 1.0, dt, grow_after, CONTRACT), far)
            slot = offs * R + count
            tl.store(lo_ptr + slot, t0, mask=take)
            tl.store(hi_ptr + slot, t1, mask=take)
            count += take.to(tl.int32)
            k = tl.where(active, k + 1, k)
            active = active & (count < R) & (near + _tau(k.to(tl.float32) + 0.5, dt, grow_after, CONTRACT) < far)
        tl.store(count_ptr + offs, count, mask=m)
        tl.store(k_ptr + ray, k, mask=m)

    @triton.jit
    def _row(ptr, r, N: tl.constexpr):
        return tl.load(ptr + r * N + tl.arange(0, N))

    @triton.jit
    def _matrix(ptr, K: tl.constexpr, N: tl.constexpr):
        return tl.load(ptr + tl.arange(0, K)[:, None] * N + tl.arange(0, N)[None, :])

    @triton.jit
    def _column(x, j: tl.constexpr, N: tl.constexpr):
        return tl.sum(tl.where(tl.arange(0, N)[None, :] == j, x, 0.0), 1)

    @triton.jit
    def _shade(alive_ptr, n_alive, o_ptr, d_ptr, lo_ptr, hi_ptr, count_ptr, table_ptr, res_ptr, dense_ptr,
               wd0, bd0, wd1, bd1, wc0g, wc0s, bc0, wc1, bc1, wc2, bc2, rgb_ptr, trans_ptr, tsum_ptr, samples_ptr,
               lo0, lo1, lo2, hi0, hi1, hi2, CONTRACT: tl.constexpr, table_size: tl.constexpr,
               levels: tl.constexpr, R: tl.constexpr, BR: tl.constexpr, H: tl.constexpr):
        """The field at each ray's round of samples, composited into the ray (render.py's _render_chunk)."""
        S: tl.constexpr = BR * R
        rows = tl.program_id(0) * BR + tl.arange(0, BR)
        rm = rows < n_alive
        ray = tl.load(alive_ptr + rows, mask=rm, other=0)
        count = tl.load(count_ptr + rows, mask=rm, other=0)
        j = tl.arange(0, R)
        valid = rm[:, None] & (j[None, :] < count[:, None])
        slot = rows[:, None] * R + j[None, :]
        lo = tl.load(lo_ptr + slot, mask=valid, other=0.0)
        hi = tl.load(hi_ptr + slot, mask=valid, other=0.0)
        t = 0.5 * (lo + hi)  # the sample stands for its interval, clipped to the ray's bounds, at its middle
        o0, o1, o2 = tl.load(o_ptr + ray * 3, mask=rm), tl.load(o_ptr + ray * 3 + 1, mask=rm), \
            tl.load(o_ptr + ray * 3 + 2, mask=rm)
        d0, d1, d2 = tl.load(d_ptr + ray * 3, mask=rm), tl.load(d_ptr + ray * 3 + 1, mask=rm), \
            tl.load(d_ptr + ray * 3 + 2, mask=rm)
        x0 = tl.reshape(o0[:, None] + d0[:, None] * t, [S])
        x1 = tl.reshape(o1[:, None] + d1[:, None] * t, [S])
        x2 = tl.reshape(o2[:, None] + d2[:, None] * t, [S])
        u0, u1, u2 = _unit(x0, x1, x2, lo0, lo1, lo2, hi0, hi1, hi2, CONTRACT)
        if CONTRACT:
            inside = u0 == u0
        else:
            inside = (x0 >= lo0) & (x0 <= hi0) & (x1 >= lo1) & (x1 <= hi1) & (x2 >= lo2) & (x2 <= hi2)
        # Hash encoding, each level's two features straight into the first density layer.
        h = tl.zeros([S, H], dtype=tl.float32) + _row(bd0, 0, H)[None, :]
        for lvl in tl.static_range(levels):
            res = tl.load(res_ptr + lvl)
            dense = tl.load(dense_ptr + lvl) != 0
            c0, f0 = _cell(u0, res)
            c1, f1 = _cell(u1, res)
            c2, f2 = _cell(u2, res)
            e0 = tl.zeros([S], dtype=tl.float32)
            e1 = tl.zeros([S], dtype=tl.float32)
            for c in tl.static_range(8):
                idx, w = _corner(c, c0, c1, c2, f0, f1, f2, res, dense, table_size)
                row = (idx + lvl * table_size) * 2
                e0 += w * tl.load(table_ptr + row)
                e1 += w * tl.load(table_ptr + row + 1)
            h += e0[:, None] * _row(wd0, 2 * lvl, H)[None, :] + e1[:, None] * _row(wd0, 2 * lvl + 1, H)[None, :]
        h = tl.maximum(h, 0.0)
        geo = tl.dot(h, _matrix(wd1, H, 16), input_precision="ieee") + _row(bd1, 0, 16)[None, :]
        sigma = tl.exp(tl.minimum(_column(geo, 0, 16) - 1.0, 15.0)) * inside.to(tl.float32)
        # Colour: geometry features (geo's columns 1..15: wc0g's row 0 is zero) and the direction's harmonics.
        c = tl.dot(geo, _matrix(wc0g, 16, H), input_precision="ieee") + _row(bc0, 0, H)[None, :]
        x, y, z = tl.reshape(d0[:, None] + t * 0, [S]), tl.reshape(d1[:, None] + t * 0, [S]), \
            tl.reshape(d2[:, None] + t * 0, [S])
        xx, yy, zz = x * x, y * y, z * z
        c += 0.28209479177387814 * _row(wc0s, 0, H)[None, :]
        c += (-0.48860251190291987 * y)[:, None] * _row(wc0s, 1, H)[None, :]
        c += (0.48860251190291987 * z)[:, None] * _row(wc0s, 2, H)[None, :]
        c += (-0.48860251190291987 * x)[:, None] * _row(wc0s, 3, H)[None, :]
        c += (1.0925484305920792 * x * y)[:, None] * _row(wc0s, 4, H)[None, :]
        c += (-1.0925484305920792 * y * z)[:, None] * _row(wc0s, 5, H)[None, :]
        c += (0.94617469575755997 * zz - 0.31539156525251999)[:, None] * _row(wc0s, 6, H)[None, :]
        c += (-1.0925484305920792 * x * z)[:, None] * _row(wc0s, 7, H)[None, :]
        c += (0.54627421529603959 * (xx - yy))[:, None] * _row(wc0s, 8, H)[None, :]
        c += (0.59004358992664352 * y * (-3.0 * xx + yy))[:, None] * _row(wc0s, 9, H)[None, :]
        c += (2.8906114426405538 * x * y * z)[:, None] * _row(wc0s, 10, H)[None, :]
        c += (0.45704579946446572 * y * (1.0 - 5.0 * zz))[:, None] * _row(wc0s, 11, H)[None, :]
        c += (0.3731763325901154 * z * (5.0 * zz - 3.0))[:, None] * _row(wc0s, 12, H)[None, :]
        c += (0.45704579946446572 * x * (1.0 - 5.0 * zz))[:, None] * _row(wc0s, 13, H)[None, :]
        c += (1.4453057213202769 * z * (xx - yy))[:, None] * _row(wc0s, 14, H)[None, :]
        c += (0.59004358992664352 * x * (-xx + 3.0 * yy))[:, None] * _row(wc0s, 15, H)[None, :]
        c = tl.maximum(c, 0.0)
        c = tl.maximum(tl.dot(c, _matrix(wc1, H, H), input_precision="ieee") + _row(bc1, 0, H)[None, :], 0.0)
        logits = tl.dot(c, _matrix(wc2, H, 16), input_precision="ieee") + _row(bc2, 0, 16)[None, :]
        r = tl.reshape(tl.sigmoid(_column(logits, 0, 16)), [BR, R])
        g = tl.reshape(tl.sigmoid(_column(logits, 1, 16)), [BR, R])
        b = tl.reshape(tl.sigmoid(_column(logits, 2, 16)), [BR, R])
        # Front to back along each ray (volume.py's weights), every sample of the round.
        tau = tl.where(valid, tl.minimum(tl.maximum(tl.reshape(sigma, [BR, R]) * (hi - lo), 0.0), 30.0), 0.0)
        t_in = tl.load(trans_ptr + ray, mask=rm, other=1.0)
        before = t_in[:, None] * tl.exp(-(tl.cumsum(tau, 1) - tau))
        w = tl.where(valid, before * (1.0 - tl.exp(-tau)), 0.0)
        tl.store(rgb_ptr + ray * 3, tl.load(rgb_ptr + ray * 3, mask=rm) + tl.sum(w * r, 1), mask=rm)
        tl.store(rgb_ptr + ray * 3 + 1, tl.load(rgb_ptr + ray * 3 + 1, mask=rm) + tl.sum(w * g, 1), mask=rm)
        tl.store(rgb_ptr + ray * 3 + 2, tl.load(rgb_ptr + ray * 3 + 2, mask=rm) + tl.sum(w * b, 1), mask=rm)
        tl.store(tsum_ptr + ray, tl.load(tsum_ptr + ray, mask=rm) + tl.sum(w * t, 1), mask=rm)
        tl.store(trans_ptr + ray, t_in * tl.exp(-tl.sum(tau, 1)), mask=rm)
        tl.store(samples_ptr + ray, tl.load(samples_ptr + ray, mask=rm) + count, mask=rm)


# -- the hash encoding ----------------------------------------------------------------------------------------

class HashEncode(torch.autograd.Function):
    """HashGrid's encoding by the Triton kernels: features [n, levels * F]; the gradient reaches the table."""

    BLOCK = 128

    @staticmethod
    def forward(ctx, x, table, res, dense, table_size: int):
        n, levels, f = x.shape[0], res.numel(), table.shape[1]
        out = torch.empty(n, levels * f, device=x.device, dtype=torch.float32)
        x = x.contiguous().float()
        dense8 = dense.to(torch.int8)
        if n:
            _hash_fwd[(triton.cdiv(n, HashEncode.BLOCK), levels)](x, table.contiguous(), res, dense8, out, n,
                                                                  table_size, levels, f, HashEncode.BLOCK)
        ctx.save_for_backward(x, res, dense8)
        ctx.table_shape, ctx.table_size = table.shape, table_size
        return out

    @staticmethod
    def backward(ctx, g):
        x, res, dense8 = ctx.saved_tensors
        n, levels = x.shape[0], res.numel()
        grad = torch.zeros(ctx.table_shape, device=x.device, dtype=torch.float32)
        if n:
            _hash_bwd[(triton.cdiv(n, HashEncode.BLOCK), levels)](x, g.contiguous().float(), res, dense8, grad, n,
                                                                  ctx.table_size, levels, ctx.table_shape[1],
                                                                  HashEncode.BLOCK)
        return None, grad, None, None, None


def hash_encode(x, table, res, dense, table_size: int):
    if x.shape[0] * res.numel() * table.shape[1] >= 2**31:
        raise ValueError(f"{x.shape[0]} points at once: the kernels index features in 32 bits; encode in chunks")
    return HashEncode.apply(x, table, res, dense, table_size)


# -- fused inference --------------------------------------------------------------------------------------------

def supported(field) -> bool:
    """The shapes the fused kernel is written for: the default field (2 features, 64 wide, 15 geometry)."""
    c = field.cfg
    return c.features == 2 and c.hidden == HIDDEN and c.geo_features == 15 and c.levels <= LEVELS_MAX


def _padded(field) -> tuple:
    """The MLP weights as the kernel reads them ([in, out], padded to 16 columns where narrower), kept on the
    field until its parameters change (in place, or moved to another device)."""
    key = tuple((p.data_ptr(), p._version) for p in field.parameters())
    kept = getattr(field, "_triton_weights", None)
    if kept is None or kept[0] != key:
        kept = (key, _pad_weights(field))
        field._triton_weights = kept
    return kept[1]


def _pad_weights(field) -> tuple:

    def t(layer):
        return layer.weight.detach().float().t().contiguous(), layer.bias.detach().float().contiguous()

    d0, d1 = t(field.density_mlp[0]), t(field.density_mlp[2])
    c0, c1, c2 = t(field.colour_mlp[0]), t(field.colour_mlp[2]), t(field.colour_mlp[4])
    dev = c0[0].device
    wc0g = torch.cat([torch.zeros(1, HIDDEN, device=dev), c0[0][:15]]).contiguous()  # geo's column 0 is density
    wc0s = c0[0][15:31].contiguous()
    wc2 = torch.zeros(HIDDEN, 16, device=dev)
    wc2[:, :3] = c2[0]
    bc2 = torch.zeros(16, device=dev)
    bc2[:3] = c2[1]
    return d0[0], d0[1], d1[0], d1[1], wc0g, wc0s, c0[1], c1[0], c1[1], wc2.contiguous(), bc2


def render_rays(field, occupied: torch.Tensor, rays_o, rays_d, near, far, step: float, grow_after: float,
                min_transmittance: float):
    """-> (rgb [n, 3] before the background, opacity [n], depth [n] along the ray, samples [n]): render.py's
    _render_chunk, fused."""
    n, dev = rays_o.shape[0], rays_o.device
    g = field.grid
    aabb = field.aabb.detach().float().cpu().tolist()
    lo, hi = aabb[0], aabb[1]
    contract = bool(field.cfg.contract)
    gres = round(occupied.numel() ** (1 / 3))
    if n * ROUND >= 2**31:
        raise ValueError(f"{n} rays at once: the kernels index samples in 32 bits; render in chunks")
    weights = _padded(field)
    rays_o, rays_d = rays_o.contiguous().float(), rays_d.contiguous().float()
    near, far = near.contiguous().float(), far.contiguous().float()
    occ8 = occupied.to(torch.int8).contiguous()
    table, dense8 = g.table.detach().float().contiguous(), g.dense.to(torch.int8)
    grow = float(grow_after) if contract else 1.0
    k = torch.zeros(n, dtype=torch.int32, device=dev)
    rgb = torch.zeros(n, 3, device=dev)
    trans = torch.ones(n, device=dev)
    t_sum = torch.zeros(n, device=dev)
    samples = torch.zeros(n, dtype=torch.int32, device=dev)
    alive = (far > near).nonzero()[:, 0].to(torch.int32)
    while alive.numel():
        m = alive.numel()
        t0s, t1s = (torch.empty(m * ROUND, device=dev) for _ in range(2))
        count = torch.empty(m, dtype=torch.int32, device=dev)
        _march[(triton.cdiv(m, 64),)](alive, m, rays_o, rays_d, near, far, k, occ8, t0s, t1s, count,
                                      *lo, *hi, step, grow, gres, contract, ROUND, 64)
        _shade[(triton.cdiv(m, BLOCK_RAYS),)](alive, m, rays_o, rays_d, t0s, t1s, count, table, g.res, dense8,
                                              *weights, rgb, trans, t_sum, samples, *lo, *hi, contract,
                                              2**g.cfg.log2_table, g.res.numel(), ROUND, BLOCK_RAYS, HIDDEN)
        alive = alive[(count == ROUND) & (trans[alive.long()] > min_transmittance)]
    opacity = 1 - trans
    depth = (t_sum / opacity.clamp(min=1e-6)).clamp(min=0)
    depth = torch.minimum(torch.maximum(depth, near), torch.maximum(far, near))
    return rgb, opacity, depth, samples


def shade_intervals(field, rays_o, rays_d, t_edges, min_transmittance: float):
    """-> (rgb [n, 3] before the background, opacity [n], depth [n], samples [n]): the field over each ray's
    intervals t_edges [n, k + 1] (the proposal's, proposal.py), composited front to back by _shade in rounds of
    ROUND intervals; a ray opaque after a round takes no more."""
    n, k, dev = rays_o.shape[0], t_edges.shape[1] - 1, rays_o.device
    g = field.grid
    aabb = field.aabb.detach().float().cpu().tolist()
    if n * ROUND >= 2**31:
        raise ValueError(f"{n} rays at once: the kernels index samples in 32 bits; render in chunks")
    rays_o, rays_d = rays_o.contiguous().float(), rays_d.contiguous().float()
    table, dense8 = g.table.detach().float().contiguous(), g.dense.to(torch.int8)
    rgb, trans, t_sum = torch.zeros(n, 3, device=dev), torch.ones(n, device=dev), torch.zeros(n, device=dev)
    samples = torch.zeros(n, dtype=torch.int32, device=dev)
    alive = torch.arange(n, dtype=torch.int32, device=dev)
    for first in range(0, k, ROUND):
        if not alive.numel():
            break
        m, take = alive.numel(), min(ROUND, k - first)
        rows = t_edges[alive.long(), first : first + take + 1].float()
        lo, hi = torch.zeros(m, ROUND, device=dev), torch.zeros(m, ROUND, device=dev)
        lo[:, :take], hi[:, :take] = rows[:, :-1], rows[:, 1:]
        count = torch.full((m,), take, dtype=torch.int32, device=dev)
        _shade[(triton.cdiv(m, BLOCK_RAYS),)](alive, m, rays_o, rays_d, lo.reshape(-1), hi.reshape(-1), count,
                                              table, g.res, dense8, *_padded(field), rgb, trans, t_sum, samples,
                                              *aabb[0], *aabb[1], bool(field.cfg.contract), 2**g.cfg.log2_table,
                                              g.res.numel(), ROUND, BLOCK_RAYS, HIDDEN)
        alive = alive[trans[alive.long()] > min_transmittance]
    opacity = 1 - trans
    return rgb, opacity, t_sum / opacity.clamp(min=1e-6), samples
