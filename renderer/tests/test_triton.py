"""The Triton kernels (renderer/nerf/triton_kernels.py) against the torch reference, in Triton's interpreter on
this CPU (TRITON_INTERPRET=1): the same kernels a GPU compiles, run op by op in numpy."""

from __future__ import annotations

import pytest
import torch

from instantxr.renderer.nerf import space
from instantxr.renderer.nerf.field import FieldConfig, RadianceField
from instantxr.renderer.nerf.occupancy import OccupancyGrid
from instantxr.renderer.nerf.render import RenderConfig, _render_chunk, ray_bounds, step_size


@pytest.fixture(scope="module")
def tk():
    """The kernels, compiled for the GPU when there is one, else run by Triton's interpreter on this CPU (the root
    conftest chooses it before triton is first imported)."""
    from instantxr.renderer.nerf import triton_kernels

    if triton_kernels.triton is None:
        pytest.skip("triton is not installed")
    if not torch.cuda.is_available() and not triton_kernels.interpreting():
        pytest.skip("no GPU, and TRITON_INTERPRET=1 was not set before triton was imported")
    return triton_kernels


DEV = "cuda" if torch.cuda.is_available() else "cpu"


def trained_like(contract: bool = False, seed: int = 0) -> RadianceField:
    """A field with weights and a table far from their initial near-zero values, so every term matters."""
    torch.manual_seed(seed)
    box = torch.tensor([[-1.0, -0.5, -1.0], [1.0, 1.5, 1.0]])
    f = RadianceField(box, FieldConfig(log2_table=12, contract=contract))
    with torch.no_grad():
        f.grid.table.uniform_(-1.0, 1.0)
        for p in f.parameters():
            if p is not f.grid.table:
                p.mul_(3.0)
    return f


def tricky_rays(n: int, seed: int = 1):
    """Random rays plus the awkward ones: rays that miss the box, start inside it, run along each axis."""
    g = torch.Generator().manual_seed(seed)
    o = torch.rand(n, 3, generator=g) * 6 - 3
    d = torch.nn.functional.normalize(torch.randn(n, 3, generator=g), dim=-1)
    o[:4] = torch.tensor([[0.1, 0.4, 0.2], [-0.3, 0.9, 0.0], [0.0, 0.5, 0.0], [0.5, 0.0, -0.5]])  # inside
    axis = torch.eye(3)
    o[4:10] = torch.tensor([[-3.0, 0.3, 0.1], [0.2, -3.0, 0.1], [0.1, 0.4, -3.0]] * 2)
    d[4:7], d[7:10] = axis, axis
    o[10:13] = torch.tensor([[5.0, 5.0, 5.0]] * 3)  # pointing away: they miss
    d[10:13] = torch.nn.functional.normalize(torch.tensor([[1.0, 1.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.3]]),
                                             dim=-1)
    return o, d


def test_hash_encoding_forward_and_backward_match_the_reference(tk):
    f = trained_like()
    g = torch.Generator().manual_seed(3)
    x = torch.rand(300, 3, generator=g)
    x[:5] = torch.tensor([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [1.0, 0.0, 0.5], [0.5, 1.0, 0.0], [0.999999, 1e-7, 1.0]])
    grid = f.grid
    ref = grid.reference(x)
    got = tk.hash_encode(x, grid.table, grid.res, grid.dense, 2**grid.cfg.log2_table)
    torch.testing.assert_close(got, ref, atol=1e-5, rtol=1e-5)
    upstream = torch.randn(ref.shape, generator=g)
    (ref_grad,) = torch.autograd.grad((ref * upstream).sum(), grid.table)
    (got_grad,) = torch.autograd.grad((tk.hash_encode(x, grid.table, grid.res, grid.dense,
                                                      2**grid.cfg.log2_table) * upstream).sum(), grid.table)
    scale = ref_grad.abs().max()
    assert float((got_grad - ref_grad).abs().max() / scale) < 1e-4  # relative to the gradient's size


@pytest.mark.parametrize("contract", [False, True])
def test_fused_render_matches_the_torch_reference(tk, contract):
    """RGB, opacity and depth within 1e-4 of render.py's chunked torch path, on rays that hit, miss, start inside
    and run along the axes, through an occupancy grid with holes; the sample counts agree exactly."""
    f = trained_like(contract)
    f.eval()
    cfg = RenderConfig(n_steps=96)
    grid = OccupancyGrid(f.aabb, 16, contract=contract)
    gen = torch.Generator().manual_seed(5)
    grid.occupied = torch.rand(16**3, generator=gen) < 0.6
    o, d = tricky_rays(48)
    near, far = ray_bounds(f, o, d, cfg)
    with torch.no_grad():
        ref = _render_chunk(f, grid, o, d, near, far, cfg, torch.zeros(1, 3))
        rgb, opacity, depth, samples = tk.render_rays(f, grid.occupied, o, d, near, far, step_size(f.aabb, cfg),
                                                      space.grows(contract), cfg.min_transmittance)
    assert int(samples.sum()) == ref.n_samples > 0
    torch.testing.assert_close(rgb, ref.rgb, atol=1e-4, rtol=0)
    torch.testing.assert_close(opacity, ref.opacity, atol=1e-4, rtol=0)
    hit = ref.opacity > 1e-3
    torch.testing.assert_close(depth[hit], ref.depth[hit], atol=1e-4 * float(far.max()), rtol=1e-4)
    if not contract:  # the rays that miss the box stay empty (contracted space has no box to miss)
        assert opacity[10:13].abs().max() == 0


@pytest.mark.parametrize("contract, fine", [(False, 16), (True, 20)])
def test_a_proposal_models_field_is_shaded_in_the_fused_kernel_as_in_torch(tk, contract, fine):
    """A proposal model on CUDA: the proposal's intervals (torch) shaded by _shade in rounds of 16 (20: a second,
    partial round) give proposal.render's RGB, opacity and depth within 1e-4, the same tricky rays."""
    from instantxr.renderer.nerf.proposal import ProposalConfig, ProposalNet, propose, render

    f = trained_like(contract)
    f.eval()
    net = ProposalNet(f.aabb, contract, ProposalConfig(coarse=24, fine=fine))
    with torch.no_grad():
        net.grid.table.uniform_(-3.0, 3.0)
    cfg = RenderConfig(n_steps=96)
    o, d = tricky_rays(40)
    near, far = ray_bounds(f, o, d, cfg)
    live = far > near
    o, d, near, far = o[live], d[live], near[live], far[live]
    with torch.no_grad():
        ref, _ = render(f, net, o, d, cfg, torch.zeros(1, 3), bounds=(near, far))
        edges = propose(net, o, d, near, far, step_size(f.aabb, cfg), None).t_edges
        rgb, opacity, depth, samples = tk.shade_intervals(f, o, d, edges, 0.0)
    assert int(samples.sum()) == ref.n_samples == o.shape[0] * fine
    torch.testing.assert_close(rgb, ref.rgb, atol=1e-4, rtol=0)
    torch.testing.assert_close(opacity, ref.opacity, atol=1e-4, rtol=0)
    hit = ref.opacity > 1e-3
    assert hit.float().mean() > 0.3
    torch.testing.assert_close(depth[hit], ref.depth[hit], atol=1e-4 * float(far.max()), rtol=1e-4)
