"""The built-in example scene: a furnished room rendered with moderngl.

It is the project's own data: the demo and the tests that must always run use it,
and its ground truth (poses and metric depth) lets tests measure pose, depth and
composite accuracy. Every surface carries non-repeating detail (3D noise of the
world position, different per object) because a repeated texture makes SfM register
views at wrong poses. Units are metres, +y is up and the floor is y = 0, so the
scene's XR transform is the identity.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from .artifact import Frame, Poses, write_transforms
from .assets.write import example_asset
from .camera import Intrinsics, gl_projection, look_at
from .gl import create_context

ROOM = np.array([[-3.0, 0.0, -2.5], [3.0, 3.0, 2.5]])  # metres


@dataclass
class Box:
    centre: tuple
    size: tuple
    colour: tuple
    yaw: float = 0.0  # radians about +y


FURNITURE = [
    # table: top and four legs
    Box((0.0, 0.74, 0.0), (1.4, 0.06, 0.8), (0.55, 0.35, 0.2), 0.3),
    *[Box((0.6 * sx * np.cos(0.3) + 0.35 * sz * np.sin(0.3), 0.36, -0.6 * sx * np.sin(0.3) + 0.35 * sz * np.cos(0.3)),
          (0.06, 0.72, 0.06), (0.4, 0.25, 0.15), 0.3) for sx in (-1, 1) for sz in (-1, 1)],
    Box((-2.2, 0.9, -1.9), (1.0, 1.8, 0.5), (0.3, 0.45, 0.6)),  # cabinet
    Box((2.0, 0.25, 1.2), (1.6, 0.5, 0.8), (0.6, 0.2, 0.25), -0.4),  # sofa seat
    Box((2.25, 0.6, 1.45), (1.6, 0.7, 0.2), (0.55, 0.18, 0.22), -0.4),  # sofa back
    Box((-1.3, 0.2, 1.3), (0.4, 0.4, 0.4), (0.8, 0.7, 0.3), 0.7),  # crate
    Box((1.6, 0.5, -1.6), (0.5, 1.0, 0.5), (0.3, 0.6, 0.35), 0.2),  # plinth
    Box((1.6, 1.15, -1.6), (0.3, 0.3, 0.3), (0.9, 0.9, 0.85), 0.9),  # box on plinth
]

VERT = """
#version 330
uniform mat4 proj;
uniform mat4 view;
in vec3 pos; in vec3 nrm; in vec3 col; in float seed;
out vec3 v_pos; out vec3 v_nrm; out vec3 v_col; out float v_seed; out float v_depth;
void main() {
    vec4 eye = view * vec4(pos, 1.0);
    v_pos = pos; v_nrm = nrm; v_col = col; v_seed = seed; v_depth = -eye.z;
    gl_Position = proj * eye;
}
"""

FRAG = """
#version 330
in vec3 v_pos; in vec3 v_nrm; in vec3 v_col; in float v_seed; in float v_depth;
layout(location = 0) out vec4 f_rgb;
layout(location = 1) out float f_depth;
float hash(vec3 p) { p = fract(p * 0.3183099 + 0.1); p *= 17.0;
                     return fract(p.x * p.y * p.z * (p.x + p.y + p.z)); }
float noise(vec3 x) {
    vec3 i = floor(x); vec3 f = fract(x); f = f * f * (3.0 - 2.0 * f);
    float a = mix(hash(i), hash(i + vec3(1, 0, 0)), f.x);
    float b = mix(hash(i + vec3(0, 1, 0)), hash(i + vec3(1, 1, 0)), f.x);
    float c = mix(hash(i + vec3(0, 0, 1)), hash(i + vec3(1, 0, 1)), f.x);
    float d = mix(hash(i + vec3(0, 1, 1)), hash(i + vec3(1, 1, 1)), f.x);
    return mix(mix(a, b, f.y), mix(c, d, f.y), f.z);
}
float fbm(vec3 x) {
    float a = 0.5, s = 0.0;
    for (int i = 0; i < 6; i++) { s += a * noise(x); x = x * 2.03 + 7.1; a *= 0.5; }
    return s;
}
void main() {
    vec3 p = v_pos + v_seed * 13.7;
    float coarse = fbm(p * 1.7);
    float fine = fbm(p * 23.0);
    vec3 tint = vec3(fbm(p * 4.1 + 3.0), fbm(p * 4.1 + 11.0), fbm(p * 4.1 + 19.0));
    vec3 albedo = v_col * (0.45 + 0.9 * coarse) * (0.7 + 0.6 * fine) + 0.25 * (tint - 0.5);
    vec3 light = vec3(0.3, 2.8, 0.4);
    vec3 l = normalize(light - v_pos);
    float lambert = max(dot(normalize(v_nrm), l), 0.0);
    f_rgb = vec4(clamp(albedo * (0.4 + 0.75 * lambert), 0.0, 1.0), 1.0);
    f_depth = v_depth;
}
"""


def _box_triangles(b: Box, inward: bool = False):
    """Vertices [36, 3] and normals [36, 3] of an oriented box."""
    c, s = np.cos(b.yaw), np.sin(b.yaw)
    rot = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    half = np.asarray(b.size) / 2
    pos, nrm = [], []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            n = np.zeros(3)
            n[axis] = sign
            u, v = np.eye(3)[(axis + 1) % 3], np.eye(3)[(axis + 2) % 3]  # the face's two axes
            corners = [n * half + (a * u + b_ * v) * half for a, b_ in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
            tri = [corners[i] for i in (0, 1, 2, 0, 2, 3)]
            normal = -n if inward else n
            pos += [rot @ p + np.asarray(b.centre) for p in tri]
            nrm += [rot @ normal] * 6
    return np.array(pos), np.array(nrm)


def scene_mesh() -> np.ndarray:
    """Interleaved vertex data: pos(3) nrm(3) col(3) seed(1).  [n, 10] float32"""
    room = Box(tuple(ROOM.mean(0)), tuple(ROOM[1] - ROOM[0]), (0.75, 0.72, 0.65))
    rows = []
    for i, b in enumerate([room, *FURNITURE]):
        p, n = _box_triangles(b, inward=(i == 0))
        col = np.broadcast_to(b.colour, p.shape)
        rows.append(np.hstack([p, n, col, np.full((len(p), 1), float(i))]))
    return np.vstack(rows).astype(np.float32)


def default_cameras(n: int, seed: int = 0) -> list[np.ndarray]:
    """n views from an ellipse inside the room, all looking at the furniture in the middle."""
    rng = np.random.default_rng(seed)
    cams = []
    for i in range(n):
        a = 2 * np.pi * i / n
        eye = (2.2 * np.cos(a), 1.3 + 0.4 * (i % 3) / 2, 1.7 * np.sin(a))
        target = (0.5 * np.cos(a + 2.4), 0.7, 0.4 * np.sin(a + 2.4)) + rng.normal(0, 0.15, 3)
        cams.append(look_at(eye, target))
    return cams


def render_views(cams, k: Intrinsics, supersample: int = 2):
    """RGB8 [n, h, w, 3] (supersampled, area-filtered) and depth [n, h, w] metres along the axis."""
    ctx = create_context()
    ctx.enable(ctx.DEPTH_TEST)
    prog = ctx.program(vertex_shader=VERT, fragment_shader=FRAG)
    vbo = ctx.buffer(scene_mesh().tobytes())
    vao = ctx.vertex_array(prog, [(vbo, "3f 3f 3f 1f", "pos", "nrm", "col", "seed")])
    near, far = 0.05, 20.0

    def target(w, h):
        rgb, dep = ctx.texture((w, h), 4), ctx.texture((w, h), 1, dtype="f4")
        return ctx.framebuffer([rgb, dep], ctx.depth_renderbuffer((w, h))), rgb, dep

    big = target(k.w * supersample, k.h * supersample)
    small = target(k.w, k.h)
    rgbs, depths = [], []
    for c2w in cams:
        prog["view"].write(np.linalg.inv(c2w).T.astype("f4").tobytes())  # GL wants column-major
        for (fbo, _, _), kk in ((big, k.scaled(k.w * supersample, k.h * supersample)), (small, k)):
            prog["proj"].write(gl_projection(kk, near, far).T.astype("f4").tobytes())
            fbo.use()
            fbo.clear(0, 0, 0, 1, depth=1.0)
            vao.render()
        img = np.frombuffer(big[1].read(), np.uint8).reshape(k.h * supersample, k.w * supersample, 4)[::-1, :, :3]
        img = img.reshape(k.h, supersample, k.w, supersample, 3).astype(np.float32).mean((1, 3))
        rgbs.append(np.round(img).astype(np.uint8))
        d = np.frombuffer(small[2].read(), np.float32).reshape(k.h, k.w)[::-1]
        depths.append(d.copy())
    ctx.release()
    return np.stack(rgbs), np.stack(depths)


def write_example(out: Path, n_views: int = 32, width: int = 320, height: int = 240,
                  test_every: int = 8, seed: int = 0) -> Poses:
    """Write photos, ground-truth poses (transforms.json), depth (depth/*.npy) and a glTF asset
    (assets/cube.glb) to out."""
    out = Path(out)
    (out / "images").mkdir(parents=True, exist_ok=True)
    (out / "depth").mkdir(exist_ok=True)
    fov_y = np.radians(60.0)
    fl = 0.5 * height / np.tan(0.5 * fov_y)
    k = Intrinsics(fl, fl, width / 2, height / 2, width, height)
    cams = default_cameras(n_views, seed)
    rgbs, depths = render_views(cams, k)
    frames = []
    for i, (c2w, rgb, d) in enumerate(zip(cams, rgbs, depths, strict=True)):
        name = f"view_{i:03d}"
        Image.fromarray(rgb).save(out / "images" / f"{name}.png")
        np.save(out / "depth" / f"{name}.npy", d)
        frames.append(Frame(f"images/{name}.png", c2w, "test" if i % test_every == test_every - 1 else "train"))
    poses = Poses(k, frames)
    # The room's box, so importing these poses needs no guess at the scene bounds.
    aabb = (ROOM + [[-0.05], [0.05]]).tolist()
    write_transforms(out / "transforms.json", poses, aabb=aabb)
    (out / "assets").mkdir(exist_ok=True)
    example_asset(out / "assets" / "cube.glb")  # the scene's glTF asset, for the demo (`instantxr asset add`)
    return poses
