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
