"""Motion-to-photon on loopback, through the whole product: the web client in Debian's Chromium (IWER as the
headset, head turning) -> poses up -> encoder -> N renderers -> H.264 -> WebCodecs -> drawn. The client
measures from the clock its pose carried to the frame drawn for it; the encoder's per-frame timing splits
the way into stages (one machine, so client and encoder epoch clocks agree). With reprojection the picture of
each display frame is also corrected for the head pose read at that frame's start: "corrected" is the time
from that pose to the frame's draw submitted (headless Chromium shows no photon: compositing is not in it).

    python -m instantxr.renderer.bench.e2e --out bench-out/e2e [--renderers 1,2,4] [--render-ms 25]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from . import machine

ROOT = Path(__file__).resolve().parents[2]
DRIVER = ROOT / "web" / "tests" / "driver.mjs"
# (label, how it is computed from a client record); they add up to motion-to-photon
STAGES = [
    ("pose up", lambda r: r["poseUp"]),  # sampled in the frame loop -> 10 ms tick -> encoder
    ("encoder queue", lambda r: r["queue"]),  # pose arrived -> the next frame tick issued it
    ("render", lambda r: r["renderer"]),  # the renderer's own time (GL + NeRF, or the synthetic wait)
    # in flight but not rendering: the other eye's request ahead of it (one render thread per renderer),
    # pipelined frames ahead of it, and the loopback link
    ("renderer wait + link", lambda r: r["render"] - r["renderer"]),
    ("reorder", lambda r: r["reorder"]),
    ("encode", lambda r: r["encode"]),  # x264 (and waiting for the previous frame's encode)
    ("transfer", lambda r: r["transfer"] + r["wait"]),  # sent -> the worker hands it to the decoder
    ("decode", lambda r: r["decode"]),
    ("display", lambda r: r["display"]),  # decoded -> the next animation frame drew it
]


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run_one(n: int, render_ms: float, eye_width: int, fps: float, seconds: float, out: Path,
            scene: str | None = None, mode: str = "frames", depth: bool = True) -> dict:
    port = free_port()
    src = [scene] if scene else ["--synthetic", str(render_ms)]
    up = subprocess.Popen([sys.executable, "-m", "instantxr.renderer.cli", "up", *src, "--renderers", str(n),
                           "--eye-width", str(eye_width), "--fps", str(fps), "--port", str(port), "--mode", mode,
                           *([] if depth else ["--no-depth"])],
                          stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                          env={**os.environ, "INSTANTXR_TOKEN": "bench"})
    try:
        line = ""
        while "session ready" not in line:
            line = up.stdout.readline()
            if not line and up.poll() is not None:
                raise RuntimeError("instantxr up failed")
        case = out / f"{mode}-n{n}"
        subprocess.run(["node", str(DRIVER), "--url", f"http://127.0.0.1:{port}/?token=bench", "--scenario", "bench",
                        "--seconds", str(seconds), "--out", str(case), "--width", "640", "--height", "360"],
                       check=True, cwd=ROOT / "web", capture_output=True, timeout=seconds + 180)
    finally:
        up.terminate()
        up.wait(timeout=30)
    r = json.loads((case / "result.json").read_text())
    recs = [x for x in r["records"] if "poseUp" in x]
    m2p = np.array([x["m2p"] for x in recs])
    stages = {name: np.array([f(x) for x in recs]) for name, f in STAGES}
    return {
        "renderers": n, "mode": mode, "depth": depth, "render_ms": None if scene else render_ms, "scene": scene,
        "eye_width": eye_width,
        "fps_target": fps, "frames": len(recs), "shown_fps": round(len(r["records"]) / seconds, 2),  # in the window
        "dropped": r["summary"]["dropped"], "client_drops": r["summary"]["clientDrops"],
        "m2p_ms_p50": float(np.percentile(m2p, 50)), "m2p_ms_p99": float(np.percentile(m2p, 99)),
        # with reprojection each display frame is corrected for the head pose read at its start: pose to draw
        "corrected_ms_p50": r["summary"]["correctedMs"],
        "stages_ms_p50": {k: float(np.percentile(v, 50)) for k, v in stages.items()},
        "stages_ms_p99": {k: float(np.percentile(v, 99)) for k, v in stages.items()},
        "stages_sum_ms_p50": float(np.percentile(sum(stages.values()), 50)),
        "codec": r["config"]["codec"], "stream": [r["config"]["width"], r["config"]["height"]],
    }


def plot(results: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = results["runs"]
    fig, ax = plt.subplots(figsize=(9, 4.2))
    x = np.arange(len(runs))
    bottom = np.zeros(len(runs))
    for name, _ in STAGES:
        v = np.array([r["stages_ms_p50"][name] for r in runs])
        ax.bar(x, v, 0.55, bottom=bottom, label=name)
        bottom += v
    ax.scatter(x, [r["m2p_ms_p50"] for r in runs], color="k", marker="_", s=900, label="motion-to-photon p50", zorder=3)
    ax.scatter(x, [r["m2p_ms_p99"] for r in runs], color="r", marker="_", s=900, label="motion-to-photon p99", zorder=3)
    ax.set_xticks(x, [f"{r['mode']} N={r['renderers']}\n{r['shown_fps']:.0f} fps shown" for r in runs], fontsize=8)
    ax.set_ylabel("ms (stage medians, stacked)")
    ax.set_title(f"Motion-to-photon on loopback, {runs[0]['stream'][0]}x{runs[0]['stream'][1]} stereo H.264, "
                 f"synthetic {runs[0]['render_ms']} ms per eye", fontsize=9)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    machine.save_figure(fig, results, path)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default="bench-out/e2e")
    ap.add_argument("--renderers", default="1,2,4")
    ap.add_argument("--modes", default="frames,tiles", help="frames: alternate frames over renderers; tiles: split")
    ap.add_argument("--render-ms", type=float, default=25.0, help="synthetic render time per eye request")
    ap.add_argument("--eye-width", type=int, default=320, help="pixels per eye (the page is 640x360)")
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--scene", help="also run N=1 with this trained scene's real renderers")
    ap.add_argument("--depth", default="on", help="on, off or on,off: frames with depth (reprojected with it) or not")
    a = ap.parse_args(argv)
    out = Path(a.out).resolve()  # the driver runs in web/
    out.mkdir(parents=True, exist_ok=True)
    results = {"machine": machine.describe(), "runs": [], "scene_runs": [], "when": time.strftime("%F %T")}
    cases = [(m, int(v), d) for m in a.modes.split(",") for v in a.renderers.split(",") for d in a.depth.split(",")]
    for mode, n, depth in cases:
        if mode == "tiles" and n == 1:
            continue  # the same as frames with one renderer
        r = run_one(n, a.render_ms, a.eye_width, a.fps, a.seconds, out, mode=mode, depth=depth == "on")
        results["runs"].append(r)
        print(f"  {mode} N={n} depth {depth}: {r['shown_fps']:.1f} fps shown, "
              f"motion-to-photon p50 {r['m2p_ms_p50']:.0f} ms, "
              f"p99 {r['m2p_ms_p99']:.0f} ms, corrected by reprojection {r['corrected_ms_p50']:.1f} ms; " +
              ", ".join(f"{k} {v:.1f}" for k, v in r["stages_ms_p50"].items()), flush=True)
        (out / "results.json").write_text(json.dumps(results, indent=1))
    if a.scene:
        r = run_one(1, 0, 96, 5, a.seconds * 2, out, scene=a.scene)
        results["scene_runs"].append(r)
        print(f"  scene N=1 at 96 px per eye: motion-to-photon p50 {r['m2p_ms_p50']:.0f} ms, corrected by "
              f"reprojection {r['corrected_ms_p50']:.1f} ms", flush=True)
    (out / "results.json").write_text(json.dumps(results, indent=1))
    plot(results, out / "e2e.png")
    print(f"wrote {out / 'results.json'} and {out / 'e2e.png'}")


if __name__ == "__main__":
    main()
