"""Headless OpenGL through EGL (Mesa llvmpipe on CPU machines, the NVIDIA driver on GPU nodes)."""

from __future__ import annotations

import importlib.util

import moderngl


class GLUnavailable(RuntimeError):
    pass


def _import_triton_first() -> None:
    # Mesa's llvmpipe and triton each carry an LLVM; importing triton after llvmpipe's is
    # loaded segfaults, and torch imports triton lazily (torch._dynamo, e.g. on the first
    # optimizer step). Loading triton before any GL context makes the two coexist.
    if importlib.util.find_spec("triton") is not None:
        import triton  # noqa: F401


def create_context() -> moderngl.Context:
    _import_triton_first()
    try:
        return moderngl.create_standalone_context(backend="egl", require=330)
    except Exception as e:  # moderngl raises bare Exception for a missing driver
        raise GLUnavailable(
            f"no headless OpenGL 3.3 context through EGL ({e}); install libegl1 libgl1-mesa-dri libegl-mesa0"
        ) from e
