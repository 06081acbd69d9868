"""Fused kernels, built by the project's install (`make`), with the plain torch code as fallback.

`hash_encode` runs the C++/OpenMP kernel on CPU tensors when it is built and falls back
to the reference implementation (HashGrid.reference) otherwise, saying so once. The same extension carries the
fused march and render (volume.py, render.py) and reuse's reprojection (renderer/reuse.py), each with its torch
version as the fallback.
"""

from __future__ import annotations

import os
import sys
from contextlib import contextmanager
from functools import cache
from pathlib import Path

import torch

CSRC = Path(__file__).parent / "csrc"
SOURCES = ("module.cpp", "hashgrid_cpu.cpp", "march_cpu.cpp", "render_cpu.cpp", "proposal_cpu.cpp", "reuse_cpu.cpp")


@cache
def cpu_ext():
    """The compiled CPU extension, or None (no compiler, or INSTANTXR_NO_KERNELS=1)."""
    if os.environ.get("INSTANTXR_NO_KERNELS") == "1":
        return None
    prebuilt = os.environ.get("INSTANTXR_KERNELS")  # a module compiled ahead (an image's), used as it is
    if prebuilt:
        import importlib.machinery
        import importlib.util

        loader = importlib.machinery.ExtensionFileLoader("instantxr_cpu", prebuilt)
        spec = importlib.util.spec_from_file_location("instantxr_cpu", prebuilt, loader=loader)
        module = importlib.util.module_from_spec(spec)
        loader.exec_module(module)
        return module
    from torch.utils.cpp_extension import load

    # -march: native on the machine that runs it; an image is built for a baseline its nodes share (x86-64-v3)
    march = os.environ.get("INSTANTXR_MARCH", "native")
    try:
        return load(name="instantxr_cpu", sources=[str(CSRC / f) for f in SOURCES],
                    extra_cflags=["-O3", f"-march={march}", "-fopenmp"], extra_ldflags=["-fopenmp"],
                    extra_include_paths=[str(CSRC)], verbose=False)
    except Exception as e:  # a failed build must not stop training: the reference path still works
        print(f"instantxr: fused CPU hash-grid kernel unavailable, using plain torch ({e})", file=sys.stderr)
        return None


class HashEncode(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x, table, res, dense, table_size):
        ext = cpu_ext()
        ctx.save_for_backward(x, table, res, dense)
        ctx.table_size = table_size
        return ext.hash_forward(x, table, res, dense, table_size)

    @staticmethod
    def backward(ctx, g):
        x, table, res, dense = ctx.saved_tensors
        grad = cpu_ext().hash_backward(g, x, table, res, dense, ctx.table_size)
        return None, grad, None, None, None


def fused_mlp(*modules) -> list[torch.Tensor]:
    """The Linear layers among modules as the fused kernels take them: each one's weight^T and bias."""
    layers = [m for m in modules if isinstance(m, torch.nn.Linear)]
    return [t for m in layers for t in (m.weight.detach().t().contiguous(), m.bias.detach().contiguous())]


_disabled = False


def enabled() -> bool:
    """False inside disabled(): every fused kernel, CPU or Triton, gives way to plain torch."""
    return not _disabled


def fused_available(x: torch.Tensor) -> bool:
    return not _disabled and x.device.type == "cpu" and x.dtype == torch.float32 and cpu_ext() is not None


@contextmanager
def disabled():
    """Use the plain torch paths (ONNX export traces those)."""
    global _disabled
    before, _disabled = _disabled, True
    try:
        yield
    finally:
        _disabled = before
