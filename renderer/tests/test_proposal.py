"""The proposal sampler's pieces: inverse transform sampling and the interlevel bound (property-based)."""

import torch
from hypothesis import given
from hypothesis import strategies as st

from instantxr.renderer.nerf.proposal import interlevel_loss, sample_edges, weights_of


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
