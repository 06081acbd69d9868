"""`make bench-reproject`: what the headset shows between frames, at the rates renderers reach.

A head path through the trained room (walk and look around, 20 s: generated, not recorded on a headset,
and saved with the results). The stream: frames rendered from the head's pose when they are issued,
arriving one frame interval later plus TRANSPORT_S (renderers that just keep up), at 2, 5, 10 and 30 fps,
through libx264 at the session's crf 23, with and without the depth strip (encoder/depth.py). The display:
every EVERY-th frame of a 90 Hz display shows the newest frame that has arrived, as it is, reprojected by
rotation (the page's quad) and reprojected with depth (the page's own shaders, read from
web/src/reproject.js and compiled here with moderngl), each against a fresh render from that display
frame's true pose: PSNR over the pixels both reprojections cover (a turn brings into view what the frame
never had, the same for both: its share is reported beside). One eye: the other is the same computation. Writes
bench-out/reproject/results.json and reproject.png.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import subprocess
import time
from pathlib import Path

import numpy as np

from ...encoder import depth as strip
from ...encoder.video import H264Decoder, H264Encoder
from ..camera import Intrinsics, gl_projection
from ..daemon import scene_pose, start_view
from . import machine
from .nerf import prepare

WEB = Path(__file__).resolve().parents[2] / "web" / "src" / "reproject.js"
ANALYSE = WEB.with_name("depthgrid.js")
DISPLAY_HZ, TRANSPORT_S = 90.0, 0.03
BACKGROUND = np.array([17, 19, 24], np.float32) / 255  # the page's clear colour, where no frame covers
METHODS = ("none", "rotation", "depth")


def yaw_pitch(yaw: float, pitch: float) -> np.ndarray:
    """World-from-head rotation: yaw about +y (from -z), then pitch up."""
    cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rx = np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])
    return ry @ rx


def head_path(start: dict, seconds: float, hz: float) -> list[np.ndarray]:
    """XR world-from-eye poses at `hz`: a slow walk 1 m ahead of the start and back, the head turning
    +-35 degrees, nodding +-8, bobbing 1.5 cm and swaying 3 cm, as a person looking around a room does."""
    out = []
    for t in np.arange(0, seconds, 1 / hz):
        yaw = start["yaw"] + np.radians(35) * np.sin(2 * np.pi * t / 6.0)
        pitch = start["pitch"] + np.radians(8) * np.sin(2 * np.pi * t / 4.0 + 1.0)
        ahead = 0.5 * (1 - np.cos(2 * np.pi * t / seconds))  # 0 -> 1 m -> 0
        fwd = np.array([-np.sin(start["yaw"]), 0, -np.cos(start["yaw"])])
        side = np.array([np.cos(start["yaw"]), 0, -np.sin(start["yaw"])])
        pos = np.asarray(start["position"]) + ahead * fwd + 0.03 * np.sin(2 * np.pi * 0.9 * t) * side
        pos = pos + [0, 0.015 * np.sin(2 * np.pi * 1.8 * t), 0]
        m = np.eye(4)
        m[:3, :3], m[:3, 3] = yaw_pitch(yaw, pitch), pos
        out.append(m)
    return out


class NerfRoom:
    """Fresh renders of the trained room from XR poses: colour and axis depth in metres, as the renderer
    daemon sends them (no depth where the field is less than half opaque)."""

    def __init__(self, scene: Path):
        from ..artifact import read_manifest
        from ..compose import HybridScene

        self.hybrid = HybridScene(scene, placements=[])
        self.manifest = read_manifest(scene)
        self.field = self.hybrid.field

    def __call__(self, k: Intrinsics, poses: list) -> list[tuple[np.ndarray, np.ndarray]]:
        out = []
        for c2w in poses:
            f = self.hybrid.render(k, scene_pose(c2w, self.manifest.scene_from_xr))
            d = f["depth"].numpy() / self.manifest.metres_to_scene
            out.append(((f["rgb"].numpy() * 255 + 0.5).astype(np.uint8),
                        np.where(f["opacity"].numpy() > 0.5, d, np.inf).astype(np.float16)))
        return out


class GLRoom:
    """The room itself (its mesh, by moderngl): exact colour and depth, and fast. It separates what the
    reprojection does from what the NeRF's depth does to it."""

    field = None

    def __call__(self, k: Intrinsics, poses: list) -> list[tuple[np.ndarray, np.ndarray]]:
        from ..example import render_views

        rgb, d = render_views(poses, k, supersample=2)  # the example's frame is XR's (metres, y up, floor 0)
        return [(c, x.astype(np.float16)) for c, x in zip(rgb, d, strict=True)]


def stream(frames: list, k: Intrinsics, with_depth: bool) -> tuple[list, list[int]]:
    """Frames through libx264 as the encoder sends them (colour, then the strip): decoded (RGB, luma) pairs
    and their bytes."""
    enc, dec = None, H264Decoder()
    pictures, sizes = [], []
    for rgb, d in frames:
        pic = np.concatenate([rgb, strip.strip(d, k.w, 1)]) if with_depth else rgb
        enc = enc or H264Encoder(k.w, pic.shape[0], crf=23)
        data, _ = enc.encode(pic, key=not sizes)
        sizes.append(len(data))
        pictures += dec.decode_with_luma(data)
    assert len(pictures) == len(frames) and pictures[0][0].shape[0] >= k.h
    return pictures, sizes


def analyse(lumas: list[np.ndarray], depth: dict) -> list[dict]:
    """The session worker's per-frame analysis, by the page's own code (web/src/depthgrid.js, in Node):
    each frame's levels, edges, farthest levels around and where they are."""
    nx, ny = depth["samples"]
    levels = [np.clip(y[depth["top"] : depth["top"] + ny, :nx].astype(np.int16) - 16, 0, 219).astype(np.uint8)
              for y in lumas]
    script = (f"import {{ analyse }} from '{ANALYSE.as_uri()}';\n"
              "const chunks = []; for await (const c of process.stdin) chunks.push(c);\n"
              "const b = Buffer.concat(chunks); const [nx, ny] = process.argv.slice(1).map(Number);\n"
              "for (let o = 0; o < b.length; o += nx * ny) { const a = analyse(b.subarray(o, o + nx * ny), nx, ny);\n"
              "  process.stdout.write(Buffer.concat([Buffer.from(a.edge), Buffer.from(a.far),\n"
              "    Buffer.from(a.farAt.buffer), Buffer.from([a.corrupt ? 1 : 0])])); }\n")
    out = subprocess.run(["node", "--input-type=module", "-e", script, str(nx), str(ny)],
                         input=b"".join(x.tobytes() for x in levels), capture_output=True, check=True).stdout
    n, rows = nx * ny, []
    for f, lv in enumerate(levels):
        o = f * (6 * n + 1)
        rows.append({"levels": lv.reshape(-1), "edge": np.frombuffer(out, np.uint8, n, o),
                     "far": np.frombuffer(out, np.uint8, n, o + n),
                     "farAt": np.frombuffer(out, np.int32, n, o + 2 * n), "corrupt": bool(out[o + 6 * n])})
    return rows


def client_shaders() -> tuple[str, str, float]:
    """The page's depth-reprojection shaders as GLSL 330, and its far distance."""
    src = WEB.read_text()
    numbers = dict(re.findall(r"^(?:export )?const (\w+) = ([\d.]+);", src, re.M))  # what ${NAME} stands for
    shader = lambda n: re.sub(r"\$\{(\w+)\}", lambda m: numbers[m.group(1)],  # noqa: E731
                              re.search(rf"const {n} = /\* glsl \*/ `(.*?)`;", src, re.S).group(1))
    vert, frag, far = shader("VERTEX"), shader("FRAGMENT"), float(numbers["FAR"])
    common = "#version 330\n#define texture2D texture\n"
    vert = common + ("#define attribute in\n#define varying out\nuniform mat4 projectionMatrix;\n"
                     "uniform mat4 modelViewMatrix;\nin vec2 uv;\n") + vert
    frag = common + "#define varying in\nout vec4 fragColour;\n#define gl_FragColor fragColour\n" + frag
    return vert, frag, far


def grid_line(n: int, count: int, scale: int) -> list[tuple[float, int]]:
    """web/src/reproject.js gridLine: the image's edge, each sample's pixel centre, the far edge."""
    inner = [((min(i * scale + scale // 2, n - 1) + 0.5) / n, i) for i in range(count)]
    return [(0.0, 0), *inner, (1.0, count - 1)]


QUAD_VERT = """#version 330
uniform mat4 mvp; in vec3 position; in vec2 uv; out vec2 vUv;
void main() { vUv = uv; gl_Position = mvp * vec4(position, 1.0); }"""
QUAD_FRAG = """#version 330
uniform sampler2D map; in vec2 vUv; out vec4 c; void main() { c = texture(map, vUv); }"""


class Reprojector:
    """What the page draws for one eye, with moderngl: the depth meshes, or the rotational quad."""

    def __init__(self, k: Intrinsics, picture_rows: int, depth: dict):
        from ..gl import create_context

        self.k, self.depth = k, depth
        self.ctx = create_context()
        self.fbo = self.ctx.simple_framebuffer((k.w, k.h), components=4)
        self.proj = gl_projection(k, 0.05, 200.0)
        vert, frag, self.far = client_shaders()
        self.mesh = self.ctx.program(vertex_shader=vert, fragment_shader=frag)
        self.quad = self.ctx.program(vertex_shader=QUAD_VERT, fragment_shader=QUAD_FRAG)
        self.grid = self._grid_vao()
        self.quad_vao = self._quad_vao(1 - k.h / picture_rows)

    def _grid_vao(self):
        d = self.depth
        xs, ys = grid_line(self.k.w, d["samples"][0], d["scale"]), grid_line(self.k.h, d["samples"][1], d["scale"])
        self.vertices = np.array([(u, v, i, j) for v, j in ys for u, i in xs], np.float32)
        nx = len(xs)
        idx = [(a, a + nx, a + 1, a + 1, a + nx, a + nx + 1) for r in range(len(ys) - 1) for c in range(nx - 1)
               for a in [r * nx + c]]
        self.frame_vbo = self.ctx.buffer(reserve=len(self.vertices) * 9 * 4)
        return self.ctx.vertex_array(self.mesh, [(self.ctx.buffer(self.vertices.tobytes()), "2f 2f", "uv", "sampleAt"),
                                                 (self.frame_vbo, "3f 4f 2f", "depthAt", "around", "farUv")],
                                     self.ctx.buffer(np.array(idx, np.int32).tobytes()))

    def _fill(self, a: dict) -> None:
        """reproject.js fillGrid: a frame's analysis as per-vertex attributes."""
        d, (nx, ny) = self.depth, self.depth["samples"]
        i, j = self.vertices[:, 2].astype(int), self.vertices[:, 3].astype(int)
        lv = a["levels"].reshape(ny, nx).astype(np.float32)
        at = lambda di, dj: lv[np.clip(j + dj, 0, ny - 1), np.clip(i + di, 0, nx - 1)]  # noqa: E731
        k = j * nx + i
        centre = lambda n, s: (np.minimum(s * d["scale"] + d["scale"] // 2, n - 1) + 0.5) / n  # noqa: E731
        far = a["farAt"][k]
        attrs = np.stack([lv[j, i], a["far"][k], a["edge"][k], at(-1, 0), at(1, 0), at(0, -1), at(0, 1),
                          centre(self.k.w, far % nx), centre(self.k.h, far // nx)], 1)
        self.frame_vbo.write(attrs.astype(np.float32).tobytes())

    def _quad_vao(self, v0: float):
        p = self.proj
        x = lambda ndc: self.far * (ndc + p[0, 2]) / p[0, 0]  # noqa: E731 (display.js frustumQuad)
        y = lambda ndc: self.far * (ndc + p[1, 2]) / p[1, 1]  # noqa: E731
        corners = [(x(-1), y(-1), -self.far, 0, v0), (x(1), y(-1), -self.far, 1, v0), (x(1), y(1), -self.far, 1, 1),
                   (x(-1), y(-1), -self.far, 0, v0), (x(1), y(1), -self.far, 1, 1), (x(-1), y(1), -self.far, 0, 1)]
        return self.ctx.vertex_array(self.quad, [(self.ctx.buffer(np.array(corners, np.float32).tobytes()),
                                                  "3f 2f", "position", "uv")])

    def _texture(self, picture: np.ndarray):
        tex = self.ctx.texture((picture.shape[1], picture.shape[0]), 3, np.ascontiguousarray(picture[::-1]).tobytes())
        tex.filter = (self.ctx.LINEAR, self.ctx.LINEAR)  # three's flipY: row 0 of the texture is the bottom
        return tex

    def _draw(self, tex, draw) -> np.ndarray:
        self.fbo.use()
        self.ctx.enable(self.ctx.DEPTH_TEST)
        self.ctx.depth_func = "<="
        self.fbo.clear(*BACKGROUND, 0.0, depth=1.0)  # alpha 0 where nothing is drawn
        tex.use(0)
        draw()
        img = np.frombuffer(self.fbo.read(components=4), np.uint8).reshape(self.k.h, self.k.w, 4)[::-1]
        tex.release()
        return img  # RGB, and alpha 255 where the frame covers

    def rotation(self, picture: np.ndarray, render: np.ndarray, now: np.ndarray) -> np.ndarray:
        model = render.copy()
        model[:3, 3] = now[:3, 3]  # display.js reprojected(): the render's rotation, the eye's position now
        self.quad["mvp"].write((self.proj @ np.linalg.inv(now) @ model).T.astype("f4").tobytes())
        self.quad["map"].value = 0
        return self._draw(self._texture(picture), self.quad_vao.render)

    def with_depth(self, picture: np.ndarray, analysis: dict, render: np.ndarray, now: np.ndarray) -> np.ndarray:
        d, k, p = self.depth, self.k, self.proj
        self._fill(analysis)
        values = {"texSize": (picture.shape[1], picture.shape[0]), "eye": (0, k.w, d["top"]),
                  "depthInfo": (d["near"], d["levels"], self.far), "grid": (*d["samples"], d["scale"]),
                  "frustum": (p[0, 0], p[1, 1], p[0, 2], p[1, 2]), "map": 0,
                  "projectionMatrix": p.T.astype("f4").tobytes(),
                  "modelViewMatrix": (np.linalg.inv(now) @ render).T.astype("f4").tobytes()}
        tex = self._texture(picture)

        def draw():
            for background in (1.0, 0.0):  # reproject.js depthMeshes: the background layer first
                for name, v in {**values, "background": background}.items():
                    if name in self.mesh:
                        self.mesh[name].write(v) if isinstance(v, bytes) else setattr(self.mesh[name], "value", v)
                self.grid.render()

        return self._draw(tex, draw)


def psnr(a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> float:
    mse = np.mean((a[mask].astype(np.float32) / 255 - b[mask].astype(np.float32) / 255) ** 2)
    return float(10 * np.log10(1 / max(mse, 1e-10)))


def evaluate(fps: float, stream_hz: float, pictures: list, analyses: list, stream_path: list, truth: dict,
             k: Intrinsics, rep: Reprojector, first_truth: np.ndarray) -> dict:
    """Each evaluated display frame (truth: its time -> (fresh render, true pose)): the newest frame that has
    arrived, shown three ways, against the fresh render."""
    step = round(stream_hz / fps)
    issued = list(range(0, len(pictures) * step, step))  # indices into the stream-rate path
    out = {m: [] for m in METHODS}
    ages, uncovered, corrupt = [], [], 0
    for t_disp, (truth_rgb, now) in truth.items():
        arrived = [i for i in issued if i / stream_hz + 1 / fps + TRANSPORT_S <= t_disp]
        if not arrived:
            continue
        n = len(arrived) - 1
        render, pic = stream_path[arrived[-1]], pictures[n][0]
        rot = rep.rotation(pic, render, now)
        # display.js: a frame whose depth reads as noise is drawn by rotation
        dep = rot if analyses[n]["corrupt"] else rep.with_depth(pic, analyses[n], render, now)
        corrupt += analyses[n]["corrupt"]
        # Compared where both reprojections cover the display: what a turn brings into view that the frame
        # never had is the same for both and is counted apart (a wider render would cover it).
        both = (rot[..., 3] > 0) & (dep[..., 3] > 0)
        shown = {"none": pic[: k.h, : k.w], "rotation": rot[..., :3], "depth": dep[..., :3]}
        for m in METHODS:
            out[m].append(psnr(shown[m], truth_rgb, both))
        uncovered.append(1 - both.mean())
        ages.append(t_disp - arrived[-1] / stream_hz)
    # a still head: the first frame from its own pose, against its own render (what H.264 alone costs)
    pic, own = pictures[0][0], stream_path[0]
    still = {m: psnr(img[..., :3], first_truth, np.ones((k.h, k.w), bool)) for m, img in
             (("decoded", pic[: k.h, : k.w]), ("rotation", rep.rotation(pic, own, own)),
              ("depth", rep.with_depth(pic, analyses[0], own, own)))}
    return {"fps": fps, **{f"psnr_{m}": float(np.mean(v)) for m, v in out.items()},
            "still_head_psnr": still, "edge_share": float(np.mean([a["edge"].mean() for a in analyses])),
            **{f"psnr_{m}_p10": float(np.percentile(v, 10)) for m, v in out.items()},
            "uncovered": float(np.mean(uncovered)), "frames_shown_age_s": float(np.mean(ages)),
            "depth_read_as_noise": corrupt,
            "display_frames": len(ages)}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default="bench-out/reproject")
    ap.add_argument("--fps", default="2,5,10,30")
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--side", type=int, default=160, help="square eye, pixels (90 degrees across)")
    ap.add_argument("--every", type=int, default=9, help="evaluate every N-th 90 Hz display frame")
    ap.add_argument("--train-seconds", type=float, default=120.0, help="training budget when the room has no model")
    ap.add_argument("--source", choices=["nerf", "gl"], default="nerf",
                    help="render the trained NeRF, or the room's own mesh (exact depth)")
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    scene = trained_room(out, a.train_seconds)
    rates = [float(f) for f in a.fps.split(",")]
    stream_hz = max(rates)
    k = Intrinsics(a.side / 2, a.side / 2, a.side / 2, a.side / 2, a.side, a.side)
    render = GLRoom() if a.source == "gl" else NerfRoom(scene)
    # The path is sampled at the display rate; stream frames sit on it at 1/stream_hz and truths between.
    start = start_view(scene, render.field)
    path = head_path(start, a.seconds, DISPLAY_HZ)
    at = lambda t: path[min(int(round(t * DISPLAY_HZ)), len(path) - 1)]  # noqa: E731
    stream_path = [at(i / stream_hz) for i in range(int(a.seconds * stream_hz))]
    shown_at = list(range(a.every // 2, len(path), a.every))
    frames, truths = rendered(out, render, k, stream_path, [path[j] for j in shown_at])
    truth = {j / DISPLAY_HZ: (t, path[j]) for j, t in zip(shown_at, truths, strict=True)}
    rows = []
    for fps in rates:
        sub = frames[:: round(stream_hz / fps)]
        plain, plain_bytes = stream(sub, k, False)
        pictures, depth_bytes = stream(sub, k, True)
        layout = strip.describe(k.h, k.w)
        rep = Reprojector(k, pictures[0][0].shape[0], layout)
        row = evaluate(fps, stream_hz, pictures, analyse([y for _, y in pictures], layout), stream_path, truth, k,
                       rep, frames[0][0])
        row.update(bytes_per_frame=float(np.mean(plain_bytes)), bytes_per_frame_depth=float(np.mean(depth_bytes)))
        rows.append(row)
        print(f"{fps:g} fps: PSNR none {row['psnr_none']:.2f}, rotation {row['psnr_rotation']:.2f}, depth "
              f"{row['psnr_depth']:.2f} dB over {row['display_frames']} display frames "
              f"({100 * row['uncovered']:.1f}% of the view uncovered); "
              f"{row['bytes_per_frame']:.0f} B/frame, {row['bytes_per_frame_depth']:.0f} with depth; "
              f"{100 * row['edge_share']:.0f}% of depth samples edges; a still head: "
              + ", ".join(f"{m} {v:.2f}" for m, v in row["still_head_psnr"].items()) + " dB", flush=True)
    results = {"machine": machine.describe(), "source": a.source, "side": a.side, "seconds": a.seconds,
               "every": a.every, "transport_s": TRANSPORT_S, "rows": rows, "path": [m.round(5).tolist() for m in path]}
    (out / "results.json").write_text(json.dumps(results, indent=1))
    plot(results, out / "reproject.png")
    print(f"wrote {out / 'results.json'} and {out / 'reproject.png'}")


def rendered(out: Path, render, k: Intrinsics, stream_poses: list, truth_poses: list) -> tuple[list, list]:
    """The stream's frames and the truths, rendered once and kept (bench-out/.../renders.npz, for the same
    poses, size and scene): evaluating a change to the reprojection then takes seconds, not a NeRF's minutes."""
    cache = out / "renders.npz"
    key = np.concatenate([np.stack(stream_poses + truth_poses).reshape(-1), [k.w, k.h, k.fl_x]])
    model = getattr(render, "manifest", None) and (Path(render.hybrid.scene) / "model.pt")
    stamp = model.stat().st_mtime if model else 0.0
    if cache.exists():
        c = np.load(cache)
        if c["key"].shape == key.shape and np.allclose(c["key"], key) and float(c["stamp"]) == stamp:
            print(f"renders from {cache}", flush=True)
            return list(zip(c["rgb"], c["depth"], strict=True)), list(c["truth"])
    t0 = time.perf_counter()
    frames = render(k, stream_poses)
    truths = [rgb for rgb, _ in render(k, truth_poses)]
    print(f"rendered {len(frames)} stream frames and {len(truths)} truths in {time.perf_counter() - t0:.0f} s",
          flush=True)
    np.savez(cache, key=key, stamp=stamp, rgb=np.stack([f[0] for f in frames]), depth=np.stack([f[1] for f in frames]),
             truth=np.stack(truths))
    return frames, truths


def trained_room(out: Path, seconds: float = math.inf, steps: int | None = None) -> Path:
    """The example room, trained for a budget (whichever of seconds and steps runs out first) unless it was."""
    from ..nerf.train import TrainConfig, Trainer

    scene = prepare("example", out / "scenes")
    if not (scene / "model.pt").exists():
        cfg = TrainConfig(max_seconds=seconds, max_steps=steps or TrainConfig.max_steps, val_every=1e9)
        print(f"training the room for {cfg.max_seconds:g} s or {cfg.max_steps} steps", flush=True)
        t = Trainer(scene, cfg)
        t.run(on_progress=lambda s: None)
        t.save()
    return scene


def room(out: Path, a) -> Path:
    """The room trained for --room-steps, or for --train-seconds where given (how the benches ran before)."""
    return trained_room(out, a.train_seconds) if a.train_seconds else trained_room(out, steps=a.room_steps)


def plot(results: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = results["rows"]
    fps = [r["fps"] for r in rows]
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.5))
    for m, marker in zip(METHODS, "sox", strict=True):
        a.plot(fps, [r[f"psnr_{m}"] for r in rows], marker + "-", label=m)
    a.set(xscale="log", xticks=fps, xticklabels=[f"{f:g}" for f in fps], xlabel="stream fps",
          ylabel="PSNR of the displayed frame (dB)", title="shown at 90 Hz against a fresh render")
    a.legend(title="reprojection")
    b.plot(fps, [r["bytes_per_frame"] / 1e3 for r in rows], "s-", label="colour")
    b.plot(fps, [r["bytes_per_frame_depth"] / 1e3 for r in rows], "o-", label="colour + depth strip")
    b.set(xscale="log", xticks=fps, xticklabels=[f"{f:g}" for f in fps], xlabel="stream fps",
          ylabel="kB per frame (libx264, crf 23)", title=f"{results['side']}x{results['side']} per eye")
    b.legend()
    machine.save_figure(fig, results, path)


if __name__ == "__main__":
    main()
