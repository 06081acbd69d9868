"""Export a trained field to ONNX, for rendering through onnxruntime without torch.

SCENE/field.onnx  (x [n, 3] world, d [n, 3] unit) -> (sigma [n], rgb [n, 3]); the
                  hash encoding is exported from the plain-torch reference (Gather,
                  BitwiseXor, opset 18), so it needs no custom operator.
SCENE/field.npz   what the numpy renderer needs besides the field: aabb, the
                  occupancy grid (and whether space past the box is contracted), the
                  render config.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import torch

from ..artifact import ArtifactError
from . import checkpoint, kernels
from .occupancy import OccupancyGrid

OPSET = 18


def _register_integer_bitwise_ops() -> None:
    """The TorchScript exporter maps xor/and only for booleans; ONNX 18 has them for integers."""

    def symbolic(bool_op, int_op):
        def emit(g, a, b):
            is_bool = a.type().scalarType() == "Bool" if a.type().kind() == "TensorType" else False
            return g.op(bool_op if is_bool else int_op, a, b)

        return emit

    for name, ops in (("bitwise_xor", ("Xor", "BitwiseXor")), ("__xor_", ("Xor", "BitwiseXor")),
                      ("bitwise_and", ("And", "BitwiseAnd")), ("__and_", ("And", "BitwiseAnd"))):
        torch.onnx.register_custom_op_symbolic(f"aten::{name}", symbolic(*ops), OPSET)


def export(scene: Path) -> Path:
    scene = Path(scene)
    field, grid, rcfg, _ = checkpoint.load(scene / "model.pt")
    if not isinstance(grid, OccupancyGrid):
        raise ArtifactError(f"{scene}: this model samples with a proposal network; the ONNX renderer marches an "
                            "occupancy grid (train with --sampler grid to export)")
    graph = field.eval()
    x = torch.rand(64, 3) * (field.aabb[1] - field.aabb[0]) + field.aabb[0]
    d = torch.nn.functional.normalize(torch.randn(64, 3), dim=-1)
    out = scene / "field.onnx"
    _register_integer_bitwise_ops()
    with kernels.disabled(), torch.no_grad():
        torch.onnx.export(graph, (x, d), str(out), input_names=["x", "d"], output_names=["sigma", "rgb"],
                          dynamic_axes={"x": {0: "n"}, "d": {0: "n"}, "sigma": {0: "n"}, "rgb": {0: "n"}},
                          opset_version=OPSET, dynamo=False)
    np.savez(scene / "field.npz", aabb=field.aabb.numpy(), occupied=grid.occupied.numpy(), contract=grid.contract,
             render_config=json.dumps(dataclasses.asdict(rcfg)))
    return out
