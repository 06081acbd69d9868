"""The fused CPU renderer equals the torch renderer it replaces."""

import pytest
import torch

from instantxr.renderer.nerf import kernels
from instantxr.renderer.nerf.field import FieldConfig, RadianceField
from instantxr.renderer.nerf.occupancy import OccupancyGrid
from instantxr.renderer.nerf.render import RenderConfig, render_infer

AABB = torch.tensor([[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]])


@pytest.mark.skipif(kernels.cpu_ext() is None, reason="fused CPU kernel did not build")
@pytest.mark.parametrize("min_transmittance", [0.0, 1e-2])
@pytest.mark.parametrize("with_grid", [True, False])
@pytest.mark.parametrize("contract", [False, True])
def test_fused_render_equals_torch_render(monkeypatch, min_transmittance, with_grid, contract):
    torch.manual_seed(0)
    field = RadianceField(AABB, FieldConfig(log2_table=12, levels=6, max_res=64, contract=contract))
    with torch.no_grad():
        field.grid.table.uniform_(-2, 2)
        field.density_mlp[-1].bias[0] = 2.0  # dense enough that rays terminate early
    grid = OccupancyGrid(AABB, 16, contract=contract)
    grid.occupied = torch.rand(16**3) < 0.6
    o = torch.randn(300, 3) * 0.3 + torch.tensor([0.0, 0.0, -2.5])
    o[:20] = torch.tensor([0.1, 0.2, 0.3])  # inside the box
    d = torch.nn.functional.normalize(torch.tensor([0.0, 0.0, 1.0]) + 0.4 * torch.randn(300, 3), dim=-1)
    cfg = RenderConfig(n_steps=200, round_samples=7, min_transmittance=min_transmittance)
    bg = torch.tensor([[0.2, 0.5, 0.9]])
    fused = render_infer(field, grid if with_grid else None, o, d, cfg, bg)
    monkeypatch.setattr(kernels, "fused_available", lambda x: False)
    ref = render_infer(field, grid if with_grid else None, o, d, cfg, bg)
    # Termination is checked per sample in the kernel and per round in torch: with a
    # threshold, the kernel stops a few samples earlier, changing results by < threshold.
    tol = 5e-4 + min_transmittance  # float32: running product vs exp of a float64 cumsum
    torch.testing.assert_close(fused.rgb, ref.rgb, atol=tol, rtol=0)
    torch.testing.assert_close(fused.opacity, ref.opacity, atol=tol, rtol=0)
    hit = ref.opacity > 0.5
    # Contracted, steps grow with distance: stopping a sample earlier moves depth in proportion to it.
    torch.testing.assert_close(fused.depth[hit], ref.depth[hit], atol=2e-2, rtol=3e-2 if contract else 0)
    if contract and min_transmittance == 0:
        return  # an opaque ray goes on to the far plane until float32 says it is done: each rounds differently
    assert fused.n_samples <= ref.n_samples
    if min_transmittance == 0:
        assert fused.n_samples == ref.n_samples


def _training_render(**kw):
    from instantxr.renderer.nerf.render import render_train

    torch.manual_seed(0)
    field = RadianceField(AABB, FieldConfig(log2_table=12, levels=6, max_res=64))
    with torch.no_grad():
        field.grid.table.uniform_(-1, 1)
    grid = OccupancyGrid(AABB, 8)
    o = torch.tensor([[0.0, 0.0, -0.9]]).repeat(64, 1)  # inside the box: samples from 0.05 to 1.9 away
    d = torch.nn.functional.normalize(torch.tensor([0.0, 0.0, 1.0]) + 0.2 * torch.randn(64, 3), dim=-1)
    out = render_train(field, grid, o, d, RenderConfig(n_steps=64), torch.ones(1, 3), torch.full((64,), 0.5),
                       **kw)
    return field, out


def test_near_gradient_scales_a_samples_gradient_by_its_squared_distance_within_the_radius():
    """The picture is the same; the field's gradient from a sample t away is (t / r)^2 of what it was, within r."""
    from instantxr.renderer.nerf.render import ScaleGradient

    x = torch.ones(4, 3, requires_grad=True)
    ScaleGradient.apply(x, torch.tensor([0.0, 0.25, 1.0, 2.0])).sum().backward()
    assert x.grad[:, 0].tolist() == [0.0, 0.25, 1.0, 2.0]
    plain_field, plain = _training_render()
    near_field, near = _training_render(near_gradient=0.8)
    torch.testing.assert_close(near.rgb, plain.rgb, atol=0, rtol=0)
    plain.rgb.sum().backward()
    near.rgb.sum().backward()
    g_plain, g_near = plain_field.grid.table.grad, near_field.grid.table.grad
    assert 0 < g_near.abs().sum() < g_plain.abs().sum()  # the near samples' share is scaled down, not all
    far_field, far = _training_render(near_gradient=1e-3)  # a radius inside the near plane: nothing scaled
    far.rgb.sum().backward()
    torch.testing.assert_close(far_field.grid.table.grad, g_plain)


def test_opacity_beyond_counts_only_what_a_ray_meets_past_that_distance():
    _, out = _training_render(beyond=0.0)
    torch.testing.assert_close(out.opacity_beyond, out.opacity)
    _, half = _training_render(beyond=1.0)
    assert (half.opacity_beyond < out.opacity - 1e-3).all() and (half.opacity_beyond > 0).all()
    _, none = _training_render(beyond=10.0)
    assert none.opacity_beyond.abs().max() == 0
    assert _training_render()[1].opacity_beyond is None
