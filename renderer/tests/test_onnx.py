"""The ONNX export renders through onnxruntime (no torch) like the torch path."""

import subprocess
import sys

import numpy as np
import pytest
import torch

from instantxr.renderer.artifact import read_transforms
from instantxr.renderer.nerf import checkpoint
from instantxr.renderer.nerf.onnx_export import export
from instantxr.renderer.nerf.render import render_view

pytestmark = pytest.mark.slow
TOLERANCE = 2e-3  # max abs difference in RGB (of 1.0), float32 in two runtimes


def test_onnx_render_matches_torch(trained_scene):
    export(trained_scene)
    code = (
        "import sys, numpy as np\n"
        "from instantxr.renderer.artifact import read_transforms\n"
        "from instantxr.renderer.nerf.ort_render import OrtField, render_view\n"
        f"scene = {str(trained_scene)!r}\n"
        "poses = read_transforms(scene + '/transforms.json')\n"
        "f = OrtField(scene)\n"
        "out = render_view(f, poses.intrinsics.scaled(64, 48), poses.split('test')[0].c2w)\n"
        "np.savez(scene + '/ort_view.npz', **out)\n"
        "assert 'torch' not in sys.modules, 'the onnxruntime path imported torch'\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]
    ort = np.load(trained_scene / "ort_view.npz")
    field, grid, rcfg, _ = checkpoint.load(trained_scene / "model.pt")
    poses = read_transforms(trained_scene / "transforms.json")
    ref = render_view(field, grid, rcfg, poses.intrinsics.scaled(64, 48),
                      torch.tensor(poses.split("test")[0].c2w, dtype=torch.float32))
    diff = np.abs(ort["rgb"] - ref["rgb"].numpy())
    print(f"onnxruntime vs torch: max |rgb| diff {diff.max():.2e}, mean {diff.mean():.2e}")
    assert np.quantile(diff, 0.999) < TOLERANCE
    hit = ref["opacity"].numpy() > 0.9
    np.testing.assert_allclose(ort["depth"][hit], ref["depth"].numpy()[hit], rtol=1e-2)


def test_onnx_render_of_a_contracted_field_matches_torch(tmp_path):
    """An unbounded scene's field (space past its box contracted, steps growing with distance) renders the same
    through onnxruntime: the export carries the contraction, the numpy march the step rule."""
    from instantxr.renderer.camera import Intrinsics
    from instantxr.renderer.nerf.field import FieldConfig, RadianceField
    from instantxr.renderer.nerf.occupancy import OccupancyGrid
    from instantxr.renderer.nerf.render import RenderConfig

    torch.manual_seed(0)
    aabb = torch.tensor([[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]])
    field = RadianceField(aabb, FieldConfig(log2_table=12, levels=6, max_res=64, contract=True))
    with torch.no_grad():
        field.grid.table.uniform_(-1, 1)
        field.density_mlp[-1].bias[0] = -2.0  # thin: rays go deep into the shell
    grid = OccupancyGrid(aabb, 16, contract=True)
    grid.occupied = torch.rand(16**3) < 0.7
    rcfg = RenderConfig(n_steps=128)
    checkpoint.save(tmp_path / "model.pt", field, grid, rcfg)
    export(tmp_path)
    k = Intrinsics(fl_x=40.0, fl_y=40.0, cx=32.0, cy=24.0, w=64, h=48)
    c2w = np.eye(4)
    c2w[:3, 3] = [0.2, 0.1, 0.5]
    code = (
        "import numpy as np\n"
        "from instantxr.renderer.camera import Intrinsics\n"
        "from instantxr.renderer.nerf.ort_render import OrtField, render_view\n"
        f"c2w = np.array({c2w.tolist()})\n"
        f"out = render_view(OrtField({str(tmp_path)!r}), Intrinsics(40.0, 40.0, 32.0, 24.0, 64, 48), c2w)\n"
        f"np.savez({str(tmp_path / 'ort.npz')!r}, **out)\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]
    ort = np.load(tmp_path / "ort.npz")
    field, grid, rcfg, _ = checkpoint.load(tmp_path / "model.pt")
    ref = render_view(field, grid, rcfg, k, torch.tensor(c2w, dtype=torch.float32))
    assert float(ref["depth"].max()) > 2.0  # what is seen lies past the box: the shell was marched
    diff = np.abs(ort["rgb"] - ref["rgb"].numpy())
    print(f"contracted, onnxruntime vs torch: max |rgb| diff {diff.max():.2e}, mean {diff.mean():.2e}")
    assert np.quantile(diff, 0.999) < TOLERANCE
