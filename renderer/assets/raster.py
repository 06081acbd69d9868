"""The GL pass: glTF models drawn headless with exactly the NeRF's camera.

Same intrinsics (camera.gl_projection), same pose convention (camera-to-world,
OpenGL axes), and depth along the camera axis in scene units, the convention of the
NeRF depth. The depth is written by the fragment shader into a float32 target rather
than linearised from the 24-bit depth buffer: a model reaching past the camera forces
a tiny near plane, and the linearised buffer was then off by 0.4% (measured); the
buffer still does the hidden-surface test, with near and far hugging the visible
models. A frame with no model in the view frustum does no GL work at all.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..camera import Intrinsics, Tile, gl_projection
from ..gl import create_context
from .gltf import Model, box_corners

VERT = """
#version 330
uniform mat4 proj; uniform mat4 view; uniform mat4 model; uniform mat3 normal_mat;
in vec3 pos; in vec3 nrm; in vec2 uv; in vec4 col;
out vec3 v_world; out vec3 v_nrm; out vec2 v_uv; out vec4 v_col; out float v_depth;
void main() {
    vec4 w = model * vec4(pos, 1.0);
    vec4 e = view * w;
    v_world = w.xyz; v_nrm = normal_mat * nrm; v_uv = uv; v_col = col; v_depth = -e.z;
    gl_Position = proj * e;
}
"""

# Simple lighting so models don't look flat: sky/ground hemisphere, a key light from above
# and a little headlight. Models without normals get flat normals from screen-space derivatives.
FRAG = """
#version 330
uniform vec4 base_colour; uniform sampler2D tex; uniform bool has_tex; uniform bool has_normals;
uniform bool unlit; uniform vec3 up; uniform vec3 key; uniform vec3 eye;
in vec3 v_world; in vec3 v_nrm; in vec2 v_uv; in vec4 v_col; in float v_depth;
layout(location = 0) out vec4 f_rgba;
layout(location = 1) out float f_depth;
void main() {
    vec4 c = base_colour * v_col;
    if (has_tex) c *= texture(tex, v_uv);
    if (!unlit) {
        vec3 n = has_normals ? normalize(v_nrm) : normalize(cross(dFdx(v_world), dFdy(v_world)));
        if (dot(n, eye - v_world) < 0.0) n = -n;  // double-sided: light the face we see
        float hemi = 0.5 + 0.5 * dot(n, up);
        float head = max(dot(n, normalize(eye - v_world)), 0.0);
        c.rgb *= 0.25 + 0.25 * hemi + 0.35 * max(dot(n, key), 0.0) + 0.3 * head;
    }
    f_rgba = vec4(clamp(c.rgb, 0.0, 1.0), 1.0);
    f_depth = v_depth;
}
"""


@dataclass
class Draw:
    model: Model
    scene_from_model: np.ndarray  # [4, 4]
    time: float = 0.0  # scene time, seconds (animations)


@dataclass
class Layer:
    """What the GL pass produced for a tile."""

    rgb: np.ndarray  # [h, w, 3] float32 in [0, 1]
    alpha: np.ndarray  # [h, w] float32, 1 where a model covers the pixel
    depth: np.ndarray  # [h, w] float32 along the camera axis, scene units; inf where uncovered


def tile_intrinsics(k: Intrinsics, tile: Tile | None) -> Intrinsics:
    t = tile or Tile.full(k)
    return Intrinsics(k.fl_x, k.fl_y, k.cx - t.x, k.cy - t.y, t.w, t.h)


def view_depth_range(draw: Draw, k: Intrinsics, w2c: np.ndarray) -> tuple[float, float] | None:
    """(nearest, farthest) axis depth of a model's box, or None when it is outside the view frustum."""
    m = w2c @ draw.scene_from_model
    cam = box_corners(draw.model.bounds(draw.time)) @ m[:3, :3].T + m[:3, 3]
    x, y, z = cam[:, 0], cam[:, 1], -cam[:, 2]  # z: depth along the axis
    # The frustum's side planes pass through the camera centre, so each is a linear test that
    # holds for corners behind the camera too: the box is out when all corners fail one test.
    outside = [z <= 0, k.fl_x * x + k.cx * z < 0, k.fl_x * x + (k.cx - k.w) * z > 0,
               -k.fl_y * y + k.cy * z < 0, -k.fl_y * y + (k.cy - k.h) * z > 0]
    if any(o.all() for o in outside):
        return None
    return float(z.min()), float(z.max())


class Rasteriser:
    """One GL context; models are uploaded once and drawn for any camera and time."""

    def __init__(self):
        self.ctx = create_context()
        self.prog = self.ctx.program(vertex_shader=VERT, fragment_shader=FRAG)
        self._uploaded: dict[int, list] = {}
        self._targets: dict[tuple[int, int], tuple] = {}
        self.draw_calls = 0  # GL passes actually run (tests check that invisible models cost none)

    def _upload(self, model: Model) -> list:
        key = id(model)  # the entry keeps the model alive, so the id is never reused while cached
        if key not in self._uploaded:
            parts = []
            for p in model.primitives:
                n = len(p.positions)
                nrm = p.normals if p.normals is not None else np.zeros((n, 3), np.float32)
                uv = p.uv if p.uv is not None else np.zeros((n, 2), np.float32)
                col = p.colours if p.colours is not None else np.ones((n, 4), np.float32)
                vbo = self.ctx.buffer(np.hstack([p.positions, nrm, uv, col]).astype("f4").tobytes())
                ibo = self.ctx.buffer(p.indices.astype("u4").tobytes())
                vao = self.ctx.vertex_array(self.prog, [(vbo, "3f 3f 2f 4f", "pos", "nrm", "uv", "col")], ibo)
                tex = None
                if p.texture is not None:
                    h, w = p.texture.shape[:2]
                    tex = self.ctx.texture((w, h), 4, np.ascontiguousarray(p.texture).tobytes())
                    tex.build_mipmaps()  # rows uploaded top first, so glTF's uv (v down) needs no flip
                parts.append((p, vao, tex))
            self._uploaded[key] = (model, parts)
        return self._uploaded[key][1]

    def forget(self, model: Model) -> None:
        """Free a model's GL objects (a session replaced or dropped it)."""
        with self.ctx:
            for _, vao, tex in self._uploaded.pop(id(model), (None, []))[1]:
                vao.release()
                if tex is not None:
                    tex.release()

    def _target(self, w: int, h: int):
        if (w, h) not in self._targets:
            colour = self.ctx.texture((w, h), 4)
            depth = self.ctx.texture((w, h), 1, dtype="f4")
            fbo = self.ctx.framebuffer([colour, depth], self.ctx.depth_renderbuffer((w, h)))
            self._targets[(w, h)] = (fbo, colour, depth)
        return self._targets[(w, h)]

    def draw(self, draws: list[Draw], k: Intrinsics, c2w: np.ndarray, tile: Tile | None = None,
             up=(0.0, 1.0, 0.0)) -> Layer | None:
        """Draw the models into a tile of the camera's image; None when none of them is in view."""
        kt = tile_intrinsics(k, tile)
        w2c = np.linalg.inv(c2w)
        visible, lo, hi = [], np.inf, 0.0
        for d in draws:
            r = view_depth_range(d, kt, w2c)
            if r is not None:
                visible.append(d)
                lo, hi = min(lo, r[0]), max(hi, r[1])
        if not visible:
            return None
        with self.ctx:  # make this context current: another one (a second scene, a test) may have been since
            return self._draw(visible, kt, c2w, w2c, lo, hi, up)

    def _draw(self, visible: list[Draw], kt: Intrinsics, c2w, w2c, lo: float, hi: float, up) -> Layer:
        far = hi * 1.01 + 1e-6
        near = max(lo * 0.99, far * 1e-5)  # a model reaching the camera is clipped there, as any renderer does
        self.draw_calls += 1
        fbo, colour, depth = self._target(kt.w, kt.h)
        fbo.use()
        self.ctx.enable(self.ctx.DEPTH_TEST)
        fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        up = np.asarray(up, np.float64) / np.linalg.norm(up)
        side = np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 0.0, 1.0])
        key = up + 0.5 * side / np.linalg.norm(side)
        u = self.prog
        u["proj"].write(gl_projection(kt, near, far).T.astype("f4").tobytes())  # GL is column-major
        u["view"].write(w2c.T.astype("f4").tobytes())
        u["up"].value = tuple(up)
        u["key"].value = tuple(key / np.linalg.norm(key))
        u["eye"].value = tuple(c2w[:3, 3])
        for d in visible:
            mats = d.model.node_matrices(d.time)
            for p, vao, tex in self._upload(d.model):
                m = d.scene_from_model @ mats[p.node]
                u["model"].write(m.T.astype("f4").tobytes())
                u["normal_mat"].write(np.linalg.inv(m[:3, :3]).astype("f4").tobytes())  # (M^-1)^T, column-major
                u["base_colour"].value = tuple(p.base_colour)
                u["has_tex"].value = tex is not None
                u["has_normals"].value = p.normals is not None
                u["unlit"].value = p.unlit
                if tex is not None:
                    tex.use(0)
                    u["tex"].value = 0
                vao.render()
        rgba = np.frombuffer(colour.read(), np.uint8).reshape(kt.h, kt.w, 4)[::-1]
        axis = np.frombuffer(depth.read(), np.float32).reshape(kt.h, kt.w)[::-1]
        alpha = (rgba[..., 3] > 0).astype(np.float32)
        return Layer(rgba[..., :3].astype(np.float32) / 255.0, alpha, np.where(alpha > 0, axis, np.inf))

    def release(self) -> None:
        for model, _ in list(self._uploaded.values()):
            self.forget(model)
        self.ctx.release()
