"""`make bench-stream`: the streaming path's throughput, order, latency and encoding quality.

1. Synthetic renderers (lognormal render times) N = 1 .. 32 behind one encoder, a client
   on loopback: delivered fps against N times one renderer's rate, drop rate, order
   violations seen by the client, and the latency the encoder adds from a frame's arrival
   to its packet leaving, split into x264 and everything else (p50, p99).
2. One renderer at 1300x1300 (mono): the encoder's own overhead beyond x264 at that size.
3. Real renderers on the built-in room (trained briefly if needed), 256x256 per eye,
   N = 1, 2, 4: fps and pose-to-packet latency.
4. Encoding alone: ms per frame, bitrate and PSNR of the decoded frames at 1300x1300 and
   2600x1300 across x264 presets, on GL renders of the room along a moving camera.

Writes bench-out/stream/results.json and stream.png.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from aiohttp import ClientSession, WSMsgType

from instantxr.encoder import protocol as p
from instantxr.encoder.server import SESSION, SessionConfig, make_app
from instantxr.encoder.video import H264Decoder, H264Encoder

from ..camera import Intrinsics, gl_projection, look_at
from . import machine


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def col(m) -> list:
    return np.asarray(m).T.reshape(-1).tolist()


def pct(xs, q) -> float | None:
    return float(np.percentile(xs, q)) if len(xs) else None


def renderer_args(synthetic_ms: float | None, sigma: float, scene: Path | None, i: int) -> list[str]:
    src = ["--synthetic", str(synthetic_ms), "--sigma", str(sigma), "--seed", str(i)] if scene is None else [str(scene)]
    return [sys.executable, "-m", "instantxr.renderer.cli", "renderer", *src, "--port", "0", "--device", "cpu"]


# The room's sessions, rendering less step by step: what each costs and what it delivers.
BEFORE = "cubic=0,accumulate=0,max_turn_deg=30,max_move=0.25"  # reuse before the cubic, coarse surround, wider limits
SCENE_VARIANTS = {
    "today": {"reuse": False},
    "reuse": {},
    "reuse+foveated": {"foveation": "high"},
    "reuse+foveated+dynamic": {"foveation": "high", "dynamic_resolution": True},
    # the same session with reuse as it was: bilinear, only rays kept, the old pose limits (renderer --reuse)
    "reuse+foveated+dynamic (before)": {"foveation": "high", "dynamic_resolution": True,
                                        "renderer_flags": ["--reuse", BEFORE]},
}


async def session_run(n: int, args_for, eye: int, fps: float, seconds: float, stereo: bool = True,
                      warmup: float = 2.0, path: list | None = None, **session: object) -> dict:
    """An encoder in this process, n renderer daemons as processes (as `instantxr up` runs them), one client
    sending a pose every 10 ms: `path`'s (XR poses at 100 Hz) or a slow turn."""
    from aiohttp import web

    port = free_port()
    app = make_app(SessionConfig("t", "r", eye_width=eye, fps=fps, stereo=stereo, **session))
    runner = web.AppRunner(app)
    await runner.setup()
    await web.TCPSite(runner, "127.0.0.1", port).start()
    session = app[SESSION]
    procs = [subprocess.Popen(args_for(i) + ["--encoder", f"ws://127.0.0.1:{port}/renderers"],
                              env={**os.environ, "INSTANTXR_RENDERER_TOKEN": "r"}) for i in range(n)]
    k = Intrinsics(eye * 0.6, eye * 0.6, eye / 2, eye / 2, eye, eye)
    proj = col(gl_projection(k, 0.05, 100.0))
    eyes = [{"viewport": [0, 0, eye, eye], "projection": proj}] * (2 if stereo else 1)
    got = []
    try:
        while len(session.renderers) < n:
            await asyncio.sleep(0.05)
        async with ClientSession() as http, http.ws_connect(f"ws://127.0.0.1:{port}/session") as ws:
            await ws.send_str(json.dumps({"type": "hello", "version": 1, "token": "t", "eyes": eyes}))
            t_start = time.monotonic()
            seq = 0

            async def poses():
                nonlocal seq
                while True:
                    a = 0.3 * np.sin(seq / 100)
                    m = path[seq % len(path)] if path else look_at((0.0, 1.4, 1.2), (np.sin(a), 1.0, 1.2 - np.cos(a)))
                    await ws.send_str(json.dumps({"type": "pose", "seq": seq, "t": time.monotonic() * 1e3,
                                                  "eyes": [col(m)] * len(eyes)}))
                    seq += 1
                    await asyncio.sleep(0.01)

            sender = asyncio.create_task(poses())
            while time.monotonic() - t_start < warmup + seconds:
                try:
                    msg = await ws.receive(timeout=1.0)
                except TimeoutError:
                    continue
                if msg.type == WSMsgType.BINARY:
                    idx, key, pseq, client_ms, *_ = p.decode_video(msg.data)
                    now = time.monotonic()
                    if now - t_start > warmup:
                        got.append((now, idx, (now * 1e3 - client_ms)))
            sender.cancel()
            stats = session.status()
    finally:
        for pr in procs:
            pr.terminate()
        for pr in procs:
            pr.wait(timeout=30)
        await runner.cleanup()
    idx, m2p = [g[1] for g in got], [g[2] for g in got]
    sent = [s for s in session.sent if s[0] - session.t0 > warmup]
    enc_total = [s[3] for s in sent]  # release -> sent
    x264 = [s[2] for s in sent]
    overhead = [a - b for a, b in zip(enc_total, x264, strict=True)]
    f = stats["frames"]
    return {"renderers": n, "eye": eye, "stereo": stereo, "target_fps": fps, "delivered_fps": len(got) / seconds,
            "order_violations": int(sum(a >= b for a, b in zip(idx, idx[1:], strict=False))),
            "drop_rate": (f["skipped"] + f["late"]) / max(f["issued"], 1), "not_issued": f["not_issued"],
            "pose_to_packet_ms_p50": pct(m2p, 50), "pose_to_packet_ms_p99": pct(m2p, 99),
            "encoder_ms_p50": pct(enc_total, 50), "encoder_ms_p99": pct(enc_total, 99),
            "x264_ms_p50": pct(x264, 50), "x264_ms_p99": pct(x264, 99),
            "overhead_beyond_x264_ms_p50": pct(overhead, 50), "overhead_beyond_x264_ms_p99": pct(overhead, 99),
            "rays_per_frame": float(np.mean([s[4] for s in sent])) if sent else None,
            "stride_last": round(session.scheduler.resolution.stride, 3)}


def encoding_sweep(sizes, presets, frames: int = 30) -> list[dict]:
    from ..example import render_views

    rows = []
    for w, h in sizes:
        eye = w // (2 if w > h else 1)
        k = Intrinsics(eye * 0.6, eye * 0.6, eye / 2, h / 2, eye, h)
        cams = [look_at((0.1 * np.sin(i / 5), 1.4, 2.0), (0.0, 0.8, 0.0)) for i in range(frames)]
        imgs, _ = render_views(cams, k, supersample=1)
        if w > h:  # stereo: the two eyes side by side (here the same view, shifted by a few pixels)
            imgs = np.concatenate([imgs, np.roll(imgs, 8, axis=2)], axis=2)
        for preset in presets:
            enc, dec = H264Encoder(w, h, 30.0, preset), H264Decoder()
            ms, nbytes, psnrs = [], 0, []
            for i, img in enumerate(imgs):
                t0 = time.perf_counter()
                data, _ = enc.encode(img, key=i == 0)
                ms.append((time.perf_counter() - t0) * 1e3)
                nbytes += len(data)
                for out in dec.decode(data):
                    mse = np.mean((out[:h, :w].astype(np.float32) - img.astype(np.float32)) ** 2)
                    psnrs.append(10 * np.log10(255.0**2 / max(mse, 1e-10)))
            row = {"width": w, "height": h, "preset": preset, "codec": enc.name, "ms_p50": pct(ms[1:], 50),
                   "ms_p99": pct(ms[1:], 99), "mbit_per_s_at_30fps": nbytes * 8 * 30 / len(imgs) / 1e6,
                   "psnr": float(np.mean(psnrs))}
            print(f"  encode {w}x{h} {preset}: {row['ms_p50']:.1f} ms p50, {row['mbit_per_s_at_30fps']:.1f} Mbit/s"
                  f" at 30 fps, PSNR {row['psnr']:.2f} dB", flush=True)
            rows.append(row)
    return rows


def plot(results: dict, path: Path) -> None:
    """One panel per part that ran (a run with --parts draws only those)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [p for p, key in ((plot_synthetic, "synthetic"), (plot_overhead, "synthetic"), (plot_scene, "scene"),
                               (plot_encoding, "encoding")) if results[key]]
    fig, axes = plt.subplots(1, max(len(panels), 1), figsize=(5.5 * max(len(panels), 1), 4.5), squeeze=False)
    for draw, ax in zip(panels, axes[0], strict=False):
        draw(results, ax)
    machine.save_figure(fig, results, path)


def plot_synthetic(results: dict, a) -> None:
    syn = results["synthetic"]
    ns = [r["renderers"] for r in syn]
    a.plot(ns, [r["delivered_fps"] for r in syn], "o-", label="delivered")
    a.plot(ns, [r["target_fps"] for r in syn], "k:", label="N x one renderer")
    a.set(xlabel="renderers", ylabel="fps", xscale="log", yscale="log", title="synthetic renderers")
    a.legend()


def plot_overhead(results: dict, b) -> None:
    syn = results["synthetic"]
    ns = [r["renderers"] for r in syn]
    b.plot(ns, [r["overhead_beyond_x264_ms_p99"] for r in syn], "o-", label="encoder beyond x264, p99")
    b.plot(ns, [r["x264_ms_p99"] for r in syn], "x--", label="x264, p99")
    b.set(xlabel="renderers", ylabel="ms", xscale="log", yscale="log", title="latency the encoder adds")
    b.legend()


def plot_scene(results: dict, ax) -> None:
    rows = results["scene"]
    labels = [f"{r.get('variant', 'today')}\nN={r['renderers']}" for r in rows]
    ax.bar(range(len(rows)), [r["delivered_fps"] for r in rows])
    ax.set(xticks=range(len(rows)), ylabel="delivered fps", title="the trained room, 256x256 stereo")
    ax.set_xticklabels(labels, fontsize=7)


def plot_encoding(results: dict, c) -> None:
    for preset in sorted({r["preset"] for r in results["encoding"]}):
        rows = [r for r in results["encoding"] if r["preset"] == preset]
        c.plot([r["ms_p50"] for r in rows], [r["psnr"] for r in rows], "o-", label=preset)
        for r in rows:
            c.annotate(f"{r['width']}x{r['height']} {r['mbit_per_s_at_30fps']:.0f} Mb/s", (r["ms_p50"], r["psnr"]),
                       fontsize=6)
    c.set(xlabel="ms per frame", ylabel="PSNR (dB)", xscale="log", title="x264 presets")
    c.legend(fontsize=7)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default="bench-out/stream")
    ap.add_argument("--renderers", default="1,2,4,8,16,32")
    ap.add_argument("--render-ms", type=float, default=100.0, help="synthetic median render time of a stereo frame")
    ap.add_argument("--sigma", type=float, default=0.25, help="synthetic lognormal sigma")
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--scene-renderers", default="1,2,4")
    ap.add_argument("--scene-variants", default=",".join(SCENE_VARIANTS))
    ap.add_argument("--scene-fps", type=float, default=10.0, help="the room's sessions' target frame rate")
    ap.add_argument("--room-steps", type=int, default=1500,
                    help="train the room for this many steps (bench-render-less's budget; a time budget moved "
                         "the figures with the machine's speed)")
    ap.add_argument("--train-seconds", type=float, help="a time budget for the room instead (as before: 120)")
    ap.add_argument("--presets", default="ultrafast,superfast,veryfast,medium")
    ap.add_argument("--parts", default="synthetic,large,scene,encoding")
    a = ap.parse_args(argv)
    parts = a.parts.split(",")
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    results = {"machine": machine.describe(), "synthetic": [], "large": [], "scene": [], "encoding": []}
    rate = 1e3 / a.render_ms

    def save():
        results["peak_rss_mb"] = machine.peak_rss_mb()
        (out / "results.json").write_text(json.dumps(results, indent=1))

    for n in (int(x) for x in a.renderers.split(",")) if "synthetic" in parts else ():
        r = asyncio.run(session_run(n, lambda i: renderer_args(a.render_ms / 2, a.sigma, None, i), 160, n * rate,
                                    a.seconds))
        print(f"  synthetic N={n}: {r['delivered_fps']:.1f} of {n * rate:.0f} fps, drops {100 * r['drop_rate']:.1f}%,"
              f" order violations {r['order_violations']}, encoder beyond x264 p99 "
              f"{r['overhead_beyond_x264_ms_p99'] or float('nan'):.2f} ms", flush=True)
        results["synthetic"].append(r)
        save()
    if "large" in parts:
        # One renderer at 1300x1300 mono, at its own rate: x264 must keep up for the overhead to mean much.
        r = asyncio.run(session_run(1, lambda i: renderer_args(a.render_ms, a.sigma, None, i), 1300, rate,
                                    a.seconds, stereo=False))
        print(f"  1300x1300: x264 p99 {r['x264_ms_p99']:.1f} ms, encoder beyond x264 p99 "
              f"{r['overhead_beyond_x264_ms_p99']:.2f} ms", flush=True)
        results["large"].append(r)
        save()
    if "scene" in parts:
        from ..daemon import start_view
        from ..nerf import checkpoint
        from .reproject import head_path, room

        scene = room(out, a)
        # bench-reproject's and bench-render-less's head path: walking and looking around, not a still head
        path = head_path(start_view(scene, checkpoint.load(scene / "model.pt")[0]), 2 * a.seconds + 10.0, 100.0)
        for variant in a.scene_variants.split(","):
            session = dict(SCENE_VARIANTS[variant])
            flags = session.pop("renderer_flags", [])
            args = lambda i, f=flags: renderer_args(None, 0.0, scene, i) + f  # noqa: E731
            for n in (int(x) for x in a.scene_renderers.split(",")):
                r = asyncio.run(session_run(n, args, 256, a.scene_fps, 2 * a.seconds, warmup=10.0, path=path,
                                            **session))
                r["variant"] = variant
                print(f"  room 256x256 stereo {variant} N={n}: {r['delivered_fps']:.2f} fps "
                      f"(target {a.scene_fps:g}), pose to packet p50 {r['pose_to_packet_ms_p50'] or float('nan'):.0f}"
                      f" ms, rays per frame {r['rays_per_frame'] or 0:.0f}, stride {r['stride_last']}", flush=True)
                results["scene"].append(r)
                save()
    if "encoding" in parts:
        results["encoding"] = encoding_sweep([(1300, 1300), (2600, 1300)], a.presets.split(","))
        save()
    plot(results, out / "stream.png")
    print(f"wrote {out / 'results.json'} and {out / 'stream.png'}")


if __name__ == "__main__":
    main()
