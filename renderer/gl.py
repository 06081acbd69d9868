"""Headless OpenGL through EGL (Mesa llvmpipe on CPU machines, the NVIDIA driver on GPU nodes)."""

from __future__ import annotations

import moderngl


class GLUnavailable(RuntimeError):
    pass


def create_context() -> moderngl.Context:
    try:
        return moderngl.create_standalone_context(backend="egl", require=330)
    except Exception as e:  # moderngl raises bare Exception for a missing driver
        raise GLUnavailable(
            f"no headless OpenGL 3.3 context through EGL ({e}); install libegl1 libgl1-mesa-dri libegl-mesa0"
        ) from e
