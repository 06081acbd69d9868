"""Numerical stability of volume rendering and marching (property-based)."""

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from instantxr.renderer.camera import ray_aabb
from instantxr.renderer.nerf import kernels, space
from instantxr.renderer.nerf.occupancy import OccupancyGrid
from instantxr.renderer.nerf.render import RenderConfig, render_infer, render_train
from instantxr.renderer.nerf.volume import (
    exclusive_cumsum_packed,
    march,
    render_weight_from_density,
)

AABB = torch.tensor([[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]])


def packed(counts):
    ray_idx = torch.repeat_interleave(torch.arange(len(counts)), torch.tensor(counts))
    return ray_idx


@given(
    counts=st.lists(st.integers(0, 40), min_size=1, max_size=8),
    log_sigma=st.floats(-9, 6),  # densities up to 1e6
    log_dt=st.floats(-9, 0),  # step sizes down to 1e-9
    seed=st.integers(0, 2**16),
)
def test_weights_are_a_sub_probability_per_ray(counts, log_sigma, log_dt, seed):
    g = torch.Generator().manual_seed(seed)
    ray_idx = packed(counts)
    m = ray_idx.numel()
    sigma = (10**log_sigma) * torch.rand(m, generator=g) * 2
    dt = (10**log_dt) * (0.5 + torch.rand(m, generator=g))
    t0 = torch.cumsum(dt, 0) - dt
    w, trans = render_weight_from_density(t0, t0 + dt, sigma, ray_idx)
    assert torch.isfinite(w).all() and torch.isfinite(trans).all()
    assert (w >= 0).all() and (w <= 1).all()
    sums = torch.zeros(len(counts)).index_add_(0, ray_idx, w)
    assert (sums <= 1 + 1e-5).all()
    assert (trans <= 1).all() and (trans >= 0).all()


def test_exclusive_cumsum_restarts_per_ray_and_keeps_precision_late():
    # 200k rays of 10 samples: a float32 global cumsum would smear late rays' sums.
    ray_idx = packed([10] * 200_000)
    x = torch.full((ray_idx.numel(),), 7.0)
    ex = exclusive_cumsum_packed(x, ray_idx).view(-1, 10)
    np.testing.assert_array_equal(ex[-1].numpy(), np.arange(10) * 7.0)
    np.testing.assert_array_equal(ex[0].numpy(), np.arange(10) * 7.0)


def test_gradients_finite_for_extreme_densities():
    ray_idx = packed([5, 5])
    sigma = torch.tensor([0.0, 1e6, 1e6, 0.0, 3.0, 1e-9, 1e-9, 1e6, 0.0, 0.0], requires_grad=True)
    t0 = torch.arange(10.0) * 1e-9
    w, _ = render_weight_from_density(t0, t0 + 1e-9, sigma, ray_idx)
    (w * torch.arange(10.0)).sum().backward()
    assert torch.isfinite(sigma.grad).all()


unit = st.floats(-1, 1, allow_nan=False)


@given(ox=st.floats(-3, 3), oy=st.floats(-3, 3), oz=st.floats(-3, 3), dx=unit, dy=unit, dz=unit,
       axis_aligned=st.booleans())
def test_ray_box_for_any_ray(ox, oy, oz, dx, dy, dz, axis_aligned):
    """Rays inside and outside the box, grazing it or parallel to its faces: finite, near <= far, inside."""
    d = torch.tensor([[dx, dy, dz]])
    if axis_aligned:  # exactly parallel to two pairs of faces
        d = torch.zeros(1, 3)
        d[0, int(abs(dx * 2.99))] = 1.0 if dy >= 0 else -1.0
    if d.norm() < 1e-3:
        return
    d = d / d.norm()
    o = torch.tensor([[ox, oy, oz]])
    near, far = ray_aabb(o, d, AABB)
    assert torch.isfinite(near).all() and torch.isfinite(far).all() or (far == near).all()
    assert (near <= far).all() and (near >= 0).all()
    if far > near + 1e-4:
        mid = o + d * (near + far) / 2
        assert ((mid >= AABB[0] - 1e-4) & (mid <= AABB[1] + 1e-4)).all()


def test_grazing_and_parallel_rays_render_finite():
    from instantxr.renderer.nerf.field import FieldConfig, RadianceField

    torch.manual_seed(0)
    field = RadianceField(AABB, FieldConfig(log2_table=12, levels=4, max_res=32))
    grid = OccupancyGrid(AABB, 16)
    o = torch.tensor([[-3.0, 1.0, 1.0], [-3.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, -5.0], [0.99, 0.99, 0.99]])
    d = torch.tensor([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [1.0, 1.0, 1.0]])
    d = d / d.norm(dim=-1, keepdim=True)
    cfg = RenderConfig(n_steps=128, round_samples=16, near=0.0)
    out = render_infer(field, grid, o, d, cfg, torch.ones(1, 3))
    near, far = ray_aabb(o, d, AABB)
    for t in (out.rgb, out.opacity, out.depth):
        assert torch.isfinite(t).all()
    assert ((out.depth >= near - 1e-5) & (out.depth <= far + 1e-5)).all()
    assert ((out.opacity >= 0) & (out.opacity <= 1)).all()
    tr = render_train(field, grid, o, d, cfg, torch.ones(5, 3), torch.full((5,), 0.5))
    tr.rgb.sum().backward()
    assert all(torch.isfinite(p.grad).all() for p in field.parameters() if p.grad is not None)


@pytest.mark.parametrize("fused", [True, False])
def test_march_skips_empty_cells_and_respects_bounds(fused, monkeypatch):
    if not fused:
        monkeypatch.setattr(kernels, "fused_available", lambda x: False)
    grid = OccupancyGrid(AABB, 8)
    grid.occupied[:] = False
    grid.occupied[grid.cell_index(torch.tensor([[0.0, 0.0, 0.0]]))] = True
    o, d = torch.tensor([[-2.0, 0.1, 0.1]]), torch.tensor([[1.0, 0.0, 0.0]])
    near, far = ray_aabb(o, d, AABB)
    ray_idx, t0, t1, k_next = march(o, d, near, far, 0.01, grid.occupied, AABB, torch.full((1,), 0.5),
                                    torch.zeros(1, dtype=torch.long), 400)
    x = o + d * ((t0 + t1) / 2)[:, None]
    assert len(ray_idx) == 25  # the one occupied cell is 0.25 wide: 25 steps of 0.01
    assert (x[:, 0] >= -1e-6).all() and (x[:, 0] <= 0.25 + 1e-6).all()
    assert (t0 >= near).all() and (t1 <= far).all()
    assert near + (k_next + 0.5) * 0.01 >= far


def test_inference_matches_training_render_without_termination():
    """The round-based renderer (early termination off) equals the one-pass differentiable one."""
    from instantxr.renderer.nerf.field import FieldConfig, RadianceField

    torch.manual_seed(1)
    field = RadianceField(AABB, FieldConfig(log2_table=12, levels=4, max_res=32))
    torch.nn.init.uniform_(field.grid.table, -3, 3)
    o = torch.randn(64, 3) * 0.2 + torch.tensor([0.0, 0.0, -2.5])
    d = torch.nn.functional.normalize(torch.tensor([0.0, 0.0, 1.0]) + 0.2 * torch.randn(64, 3), dim=-1)
    cfg = RenderConfig(n_steps=256, round_samples=8, min_transmittance=0.0)
    bg = torch.rand(1, 3)
    a = render_infer(field, None, o, d, cfg, bg)
    grid = OccupancyGrid(AABB, 8)
    with torch.no_grad():
        b = render_train(field, grid, o, d, cfg, bg.expand(64, 3), torch.full((64,), 0.5))
    torch.testing.assert_close(a.rgb, b.rgb, atol=1e-4, rtol=1e-4)
    torch.testing.assert_close(a.opacity, b.opacity, atol=1e-4, rtol=1e-4)


@pytest.mark.skipif(kernels.cpu_ext() is None, reason="fused CPU kernel did not build")
@given(seed=st.integers(0, 10_000), res=st.sampled_from([4, 8, 16]), quota=st.sampled_from([1, 7, 1000]),
       contract=st.booleans())
def test_fused_march_equals_reference(seed, res, quota, contract):
    g = torch.Generator().manual_seed(seed)
    n = 64
    o = torch.rand(n, 3, generator=g) * 4 - 2
    o[:8] = torch.tensor([-3.0, 0.3, 0.3])  # outside, pointing in
    d = torch.nn.functional.normalize(torch.randn(n, 3, generator=g), dim=-1)
    d[:4] = torch.tensor([1.0, 0.0, 0.0])  # parallel to four faces
    near, far = ray_aabb(o, d, AABB)
    if contract:  # all of space, out to 10 box diagonals
        near, far = torch.full((n,), 0.05), torch.full((n,), 10 * float((AABB[1] - AABB[0]).norm()))
    occ = torch.rand(res**3, generator=g) < 0.4
    off = torch.rand(n, generator=g)
    k0 = torch.randint(0, 5, (n,), generator=g)
    step = 0.013
    a = march(o, d, near, far, step, occ, AABB, off, k0, quota, contract)
    with kernels.disabled():
        b = march(o, d, near, far, step, occ, AABB, off, k0, quota, contract)
    # Contracted, a step that lands within float32 rounding of a cell face or the far plane may go either way
    # (the kernel computes its steps in float32, torch in float64): one ray in ten may differ by a sample.
    na, nb = (torch.bincount(r[0], minlength=n) for r in (a, b))
    same = na == nb
    assert (~same).sum() <= (n // 10 if contract else 0) and ((na - nb).abs() <= 1).all()
    in_a, in_b = same[a[0]], same[b[0]]
    torch.testing.assert_close(a[0][in_a], b[0][in_b])
    torch.testing.assert_close(a[1][in_a], b[1][in_b], atol=1e-4, rtol=1e-5)
    torch.testing.assert_close(a[2][in_a], b[2][in_b], atol=1e-4, rtol=1e-5)
    # k_next agrees where a ray has more to march; past the box both are past `far`.
    grow = space.grows(contract)
    t_a, t_b = (near + space.tau_at(k + off, step, grow) for k in (a[3], b[3]))
    more = (t_b < far) & same
    torch.testing.assert_close(a[3][more], b[3][more])
    assert (t_a[~more] >= far[~more] * (1 - 1e-5)).all()


@given(counts=st.lists(st.integers(1, 12), min_size=1, max_size=5), seed=st.integers(0, 1000))
def test_distortion_loss_equals_its_quadratic_definition(counts, seed):
    from instantxr.renderer.nerf.volume import distortion_loss

    g = torch.Generator().manual_seed(seed)
    ray_idx = packed(counts)
    m = ray_idx.numel()
    w = torch.rand(m, generator=g, dtype=torch.float64) / 4
    dt = torch.rand(m, generator=g, dtype=torch.float64) * 0.1 + 0.01
    t = torch.cat([torch.cumsum(dt[ray_idx == r], 0) for r in range(len(counts))])
    got = distortion_loss(w, t, dt, ray_idx, len(counts))
    for r in range(len(counts)):
        sel = ray_idx == r
        wr, tr, dr = w[sel], t[sel], dt[sel]
        want = (wr[:, None] * wr[None, :] * (tr[:, None] - tr[None, :]).abs()).sum() + (wr**2 * dr).sum() / 3
        torch.testing.assert_close(got[r], want)
