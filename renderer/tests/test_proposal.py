"""The proposal sampler's pieces: inverse transform sampling and the interlevel bound (property-based), and its
fused CPU kernel against torch."""

import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from instantxr.renderer.nerf import kernels
from instantxr.renderer.nerf.field import FieldConfig, RadianceField
from instantxr.renderer.nerf.proposal import ProposalConfig, ProposalNet, interlevel_loss, sample_edges, weights_of
from instantxr.renderer.nerf.render import RenderConfig, ray_bounds, render_infer


@given(bin_=st.integers(0, 31), fine=st.integers(2, 32), jitter=st.floats(0, 0.999))
def test_the_draws_go_where_the_weight_is(bin_, fine, jitter):
    """All of a ray's weight in one bin: every inner edge lands in that bin, the edges are sorted, and the first
    and last are the ray's ends (nothing beyond them is ever lost)."""
    s_bins = torch.linspace(0, 64, 33)[None]
    w = torch.zeros(1, 32)
    w[0, bin_] = 1.0
    e = sample_edges(s_bins, w, fine, torch.tensor([jitter]))[0]
    assert e[0] == 0 and e[-1] == 64
    assert (e[1:] >= e[:-1]).all()
    lo, hi = s_bins[0, bin_], s_bins[0, bin_ + 1]
    inner = e[1:-1]
    assert ((inner >= lo - 1e-4) & (inner <= hi + 1e-4)).float().mean() == 1.0


@given(seed=st.integers(0, 2**16), fine=st.integers(2, 24))
def test_the_draws_follow_the_histogram(seed, fine):
    """Evenly spaced draws (inference): the histogram's mass between consecutive edges is 1/fine each, within
    the padding that keeps every bin drawable."""
    g = torch.Generator().manual_seed(seed)
    w = torch.rand(1, 16, generator=g) ** 4
    s_bins = torch.cumsum(torch.rand(1, 17, generator=g) + 0.1, 1)
    e = sample_edges(s_bins, w, fine, None)
    # mass of the piecewise-constant histogram below each edge
    frac = ((e[0, :, None] - s_bins[0, None, :-1]) / (s_bins[0, 1:] - s_bins[0, :-1])).clamp(0, 1)
    pdf = w[0] + 1e-4 * w.sum()
    mass = (frac * pdf).sum(1) / pdf.sum()
    torch.testing.assert_close(mass, torch.linspace(0, 1, fine + 1), atol=1e-4, rtol=0)


def test_the_interlevel_loss_is_zero_where_the_proposal_bounds_the_field_and_grows_where_it_does_not():
    s_bins = torch.linspace(0, 8, 9)[None]
    w_prop = torch.tensor([[0, 0, 0.1, 0.8, 0.1, 0, 0, 0]])
    s_fine = torch.tensor([[0.0, 2.5, 3.5, 8.0]])
    w_fine = torch.tensor([[0.05, 0.8, 0.1]])  # each under what its bins hold
    assert interlevel_loss(s_bins, w_prop, s_fine, w_fine).item() == 0
    w_far = torch.tensor([[0.0, 0.1, 0.0]])
    far_fine = torch.tensor([[0.0, 6.0, 7.0, 8.0]])  # weight where the proposal has none
    assert interlevel_loss(s_bins, w_prop, far_fine, w_far).item() > 0.09
    w_prop_g = w_prop.clone().requires_grad_()
    interlevel_loss(s_bins, w_prop_g, far_fine, w_far).sum().backward()
    assert w_prop_g.grad[0, 6] < 0  # the loss pulls the proposal up where the field is


def test_weights_of_an_opaque_interval_are_one_and_stop_the_ray():
    t = torch.tensor([[0.0, 1, 2, 3]])
    w = weights_of(torch.tensor([[0.0, 1e4, 1.0]]), t)
    torch.testing.assert_close(w, torch.tensor([[0.0, 1.0, 0.0]]))


@pytest.mark.skipif(kernels.cpu_ext() is None, reason="fused CPU kernel did not build")
@pytest.mark.parametrize("min_transmittance", [0.0, 1e-2])
@pytest.mark.parametrize("contract", [False, True])
def test_the_fused_proposal_render_equals_the_torch_one(monkeypatch, min_transmittance, contract):
    """Random fields and rays: ones that start inside the box, miss it, run along an axis, and end at an asset
    (t_max) in front of the box or inside it."""
    torch.manual_seed(0)
    aabb = torch.tensor([[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]])
    field = RadianceField(aabb, FieldConfig(log2_table=12, levels=6, max_res=64, contract=contract))
    net = ProposalNet(aabb, contract, ProposalConfig(coarse=48, fine=12))
    with torch.no_grad():
        field.grid.table.uniform_(-2, 2)
        field.density_mlp[-1].bias[0] = 2.0  # dense enough that rays terminate early
        net.grid.table.uniform_(-3, 3)
        net.mlp[-1].bias[0] = 1.0
    n = 400
    o = torch.randn(n, 3) * 0.3 + torch.tensor([0.0, 0.0, -2.5])
    o[:20] = torch.tensor([0.1, 0.2, 0.3])  # inside the box
    d = torch.nn.functional.normalize(torch.tensor([0.0, 0.0, 1.0]) + 0.4 * torch.randn(n, 3), dim=-1)
    d[20:40] = torch.tensor([0.0, 0.0, 1.0])  # along an axis
    d[40:60] = torch.tensor([0.0, 1.0, 0.0])  # beside the box: misses it unless contracted
    t_max = torch.full((n,), torch.inf)
    t_max[60:80], t_max[80:100] = 0.5, 2.2  # an asset in front of the box, and one inside it
    cfg = RenderConfig(n_steps=200, min_transmittance=min_transmittance)
    bg = torch.rand(n, 3)
    fused = render_infer(field, net, o, d, cfg, bg, t_max)
    monkeypatch.setattr(kernels, "fused_available", lambda x: False)
    ref = render_infer(field, net, o, d, cfg, bg, t_max)
    tol = 2e-4 + min_transmittance  # the kernel stops each ray once it is opaque; torch takes every sample
    torch.testing.assert_close(fused.rgb, ref.rgb, atol=tol, rtol=0)
    torch.testing.assert_close(fused.opacity, ref.opacity, atol=tol, rtol=0)
    hit = ref.opacity > 0.5
    assert hit.float().mean() > 0.3
    # What the kernel leaves behind an opaque ray (transmittance < min_transmittance) lies at most at the far end.
    bound = 2e-3 + 2 * min_transmittance * ray_bounds(field, o, d, cfg)[1][hit]
    assert ((fused.depth[hit] - ref.depth[hit]).abs() <= bound).all()
    assert fused.n_samples <= ref.n_samples
    if min_transmittance == 0:
        assert fused.n_samples == ref.n_samples


@pytest.mark.parametrize("change, says", [
    ({"config": {"coarse": 10**6}}, "coarse 1000000 must be"), ({"config": {"fine": 0}}, "fine 0 must be"),
    ({"config": {"coarse": 64.0}}, "coarse 64.0 must be"), ({"config": {"hidden": 4096}}, "hidden 4096 must be"),
    ({"config": {"levels_x": 3}}, "unexpected keyword"), ({"contract": True}, "box or contraction"),
    ({"weights": torch.zeros(3)}, "cannot be used")])
def test_a_model_whose_proposal_is_out_of_bounds_is_refused_in_one_line(tmp_path, change, says):
    """model.pt comes from a training Job's storage: its proposal's sizes are checked before anything is
    allocated by them (the fused kernel sizes a ray's stack arrays by them), and it must be the field's."""
    from instantxr.renderer.artifact import ArtifactError
    from instantxr.renderer.nerf import checkpoint
    from instantxr.renderer.nerf.occupancy import OccupancyGrid

    aabb = torch.tensor([[-1.0] * 3, [1.0] * 3])
    field, net = RadianceField(aabb, FieldConfig(log2_table=10, levels=4)), ProposalNet(aabb, False, ProposalConfig())
    state = net.state()
    for k, v in change.items():
        state[k] = state[k] | v if isinstance(v, dict) else v
    checkpoint.save(tmp_path / "model.pt", field, OccupancyGrid(aabb, 8), RenderConfig(), proposal=state)
    with pytest.raises(ArtifactError, match=says) as e:
        checkpoint.load(tmp_path / "model.pt")
    assert "\n" not in str(e.value)
