import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from instantxr.renderer.nerf import kernels
from instantxr.renderer.nerf.field import FieldConfig, HashGrid, RadianceField

needs_kernel = pytest.mark.skipif(kernels.cpu_ext() is None, reason="fused CPU kernel did not build")


@needs_kernel
@given(seed=st.integers(0, 1000), log2_table=st.sampled_from([10, 14, 17]))
def test_fused_hash_encoding_equals_reference(seed, log2_table):
    g = torch.Generator().manual_seed(seed)
    grid = HashGrid(FieldConfig(log2_table=log2_table))
    with torch.no_grad():
        grid.table.uniform_(-1, 1, generator=g)
    x = torch.rand(3000, 3, generator=g)
    corners = [[0, 0, 0], [1, 1, 1], [1, 0, 1], [0, 1, 0], [1, 1, 0], [0.5, 1, 0.5], [1, 0.999, 0], [0, 0, 1]]
    x[:8] = torch.tensor(corners)
    x[8:16] = x[8:16] * 1.2 - 0.1  # outside the box: clamped to it
    a = grid(x)
    b = grid.reference(x)
    torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)
    go = torch.randn(a.shape, generator=g)
    (ga,) = torch.autograd.grad(a, grid.table, go)
    (gb,) = torch.autograd.grad(grid.reference(x), grid.table, go)
    torch.testing.assert_close(ga, gb, atol=1e-4, rtol=1e-4)


def test_hash_grid_at_the_box_boundary_is_continuous():
    """Points just inside and exactly on the faces of the box encode to nearly the same features."""
    grid = HashGrid(FieldConfig(log2_table=14))
    with torch.no_grad():
        grid.table.uniform_(-1, 1)
    on = torch.tensor([[1.0, 0.3, 0.7], [0.0, 0.5, 0.5], [1.0, 1.0, 1.0], [0.0, 0.0, 0.0]])
    inside = on.clamp(1e-6, 1 - 1e-6)
    for f in (grid, grid.reference):
        a, b = f(on), f(inside)
        assert torch.isfinite(a).all()
        torch.testing.assert_close(a, b, atol=1e-2, rtol=0)  # slope <= max_res * 2 per unit; a jump is O(1)


def test_density_finite_and_zero_outside_the_box_with_finite_gradients():
    torch.manual_seed(0)
    field = RadianceField(torch.tensor([[-1.0] * 3, [1.0] * 3]), FieldConfig(log2_table=12))
    with torch.no_grad():
        field.density_mlp[-1].bias.fill_(50.0)  # push pre-activations far past exp's range
    x = torch.tensor([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [1.5, 0.0, 0.0], [0.0, -3.0, 0.0]])
    d = torch.nn.functional.normalize(torch.randn(4, 3), dim=-1)
    sigma, rgb = field(x, d)
    assert torch.isfinite(sigma).all() and torch.isfinite(rgb).all()
    assert sigma[2] == 0 and sigma[3] == 0
    sigma.sum().backward()
    assert all(torch.isfinite(p.grad).all() for p in field.parameters() if p.grad is not None)


def test_fp16_and_bf16_paths_are_finite():
    torch.manual_seed(0)
    field = RadianceField(torch.tensor([[-1.0] * 3, [1.0] * 3]), FieldConfig(log2_table=12))
    x = torch.rand(256, 3) * 2 - 1
    d = torch.nn.functional.normalize(torch.randn(256, 3), dim=-1)
    ref_sigma, ref_rgb = field(x, d)
    for dtype in (torch.bfloat16, torch.float16):
        with torch.autocast("cpu", dtype=dtype):
            sigma, rgb = field(x, d)
        assert sigma.dtype == torch.float32 and rgb.dtype == torch.float32
        assert torch.isfinite(sigma).all() and torch.isfinite(rgb).all()
        torch.testing.assert_close(rgb, ref_rgb, atol=0.05, rtol=0)


def test_a_pod_seeds_its_compile_cache_from_the_image_once(tmp_path, monkeypatch):
    from instantxr.renderer.nerf.field import seed_compile_cache

    seed, cache = tmp_path / "image-cache", tmp_path / "pod-tmp" / "inductor"
    (seed / "fx").mkdir(parents=True)
    (seed / "fx" / "entry").write_text("compiled")
    monkeypatch.setenv("INSTANTXR_COMPILE_CACHE_SEED", str(seed))
    monkeypatch.setenv("TORCHINDUCTOR_CACHE_DIR", str(cache))
    seed_compile_cache()
    assert (cache / "fx" / "entry").read_text() == "compiled"
    (cache / "fx" / "entry").write_text("newer, the pod's own")
    seed_compile_cache()  # a cache the pod has is never overwritten
    assert (cache / "fx" / "entry").read_text() == "newer, the pod's own"
