"""Soak the encoder (`make bench-soak`): good viewers beside hostile clients and renderers, for minutes.

One `instantxr-encoder` process, two synthetic renderers that behave, and two good viewers (poses at 100 Hz)
in this process; a second process of this module (`--hostile`) plays everything else at once, all the
time: a pose flood, a viewer that stops reading (reconnecting each time it is cut off), sockets that never
say hello, garbage and mutated messages, connect/disconnect churn, a renderer that never answers and one
that sends garbage. Every second it records the encoder's resident memory and each good viewer's frames.
What it shows: memory flat and the good viewers' frame rate unharmed. JSON and a plot in --out.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import random
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from aiohttp import ClientSession, WSMsgType

from ..up import stop_all

TOKEN, RTOKEN = "soak-token", "soak-renderer-token"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def hello(eye: int = 160) -> str:
    f = 1.2  # a 80-degree-ish frustum: projection[0][0] = f, [1][1] = f * aspect
    proj = [f, 0, 0, 0, 0, f * 4 / 3, 0, 0, 0, 0, -1.002, -1, 0, 0, -0.2, 0]
    return json.dumps({"type": "hello", "version": 1, "token": TOKEN,
                       "eyes": [{"viewport": [0, 0, eye, eye * 3 // 4], "projection": proj}] * 2})


def pose(seq: int) -> str:
    eye = [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 1.6, 0, 1]
    return json.dumps({"type": "pose", "seq": seq, "t": time.time() * 1e3, "eyes": [eye, eye]})


def rss_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


# -- the good side ----------------------------------------------------------------------------------------

async def good_viewer(port: int, counts: list[int], stop: asyncio.Event) -> None:
    """Watches until stopped, reconnecting if dropped; counts[0] is its video packets so far."""
    while not stop.is_set():
        try:
            async with ClientSession() as http, http.ws_connect(f"ws://127.0.0.1:{port}/session") as ws:
                await ws.send_str(hello())

                async def send():
                    seq = 0
                    while True:
                        await ws.send_str(pose(seq))
                        seq += 1
                        await asyncio.sleep(0.01)

                sender = asyncio.create_task(send())
                try:
                    while not stop.is_set():
                        try:
                            msg = await ws.receive(timeout=0.5)
                        except TimeoutError:
                            continue
                        if msg.type == WSMsgType.BINARY:
                            counts[0] += 1
                        elif msg.type not in (WSMsgType.TEXT,):
                            break
                finally:
                    sender.cancel()
        except OSError:
            await asyncio.sleep(0.5)


async def soak(seconds: float, calm: float) -> dict:
    port = free_port()
    env = {**os.environ, "INSTANTXR_TOKEN": TOKEN, "INSTANTXR_RENDERER_TOKEN": RTOKEN}
    procs = [subprocess.Popen([sys.executable, "-m", "instantxr.encoder", "--port", str(port), "--eye-width", "160",
                               "--fps", "30"], env=env, stderr=subprocess.DEVNULL)]
    enc = procs[0]
    try:
        await asyncio.sleep(2.0)
        for i in range(2):
            procs.append(subprocess.Popen([sys.executable, "-m", "instantxr.renderer.cli", "renderer", "--synthetic",
                                           "15", "--sigma", "0.2", "--seed", str(i), "--port", "0", "--encoder",
                                           f"ws://127.0.0.1:{port}/renderers"], env=env, stderr=subprocess.DEVNULL))
        await asyncio.sleep(8.0)  # renderers import numpy and join
        stop = asyncio.Event()
        counts = [[0], [0]]
        viewers = [asyncio.create_task(good_viewer(port, c, stop)) for c in counts]
        await asyncio.sleep(5.0)
        hostile = None
        samples, last, t0 = [], [c[0] for c in counts], time.monotonic()
        while (t := time.monotonic() - t0) < seconds:
            if hostile is None and t >= calm:  # the good viewers alone first: the reference
                hostile = subprocess.Popen([sys.executable, "-m", "instantxr.encoder.bench.soak", "--hostile",
                                            str(port)], env=env, stderr=subprocess.DEVNULL)
                procs.append(hostile)
            await asyncio.sleep(1.0)
            now = [c[0] for c in counts]
            samples.append({"t": round(time.monotonic() - t0, 2), "rss_mib": round(rss_mib(enc.pid), 1),
                            "fps": [b - a for a, b in zip(last, now, strict=True)],
                            "encoder_alive": enc.poll() is None, "hostile": hostile is not None})
            last = now
            if int(t) % 30 == 0:
                print(f"soak: {t:5.0f} s  encoder {samples[-1]['rss_mib']:6.1f} MiB  good viewers "
                      f"{samples[-1]['fps']} fps", file=sys.stderr, flush=True)
        stop.set()
        await asyncio.gather(*viewers, return_exceptions=True)
    finally:
        stop_all(procs)
    return summarise(samples, seconds, calm)


def summarise(samples: list[dict], seconds: float, calm: float) -> dict:
    rss = np.array([s["rss_mib"] for s in samples])
    fps = np.array([s["fps"] for s in samples], float)
    attacked = np.array([s["hostile"] for s in samples])
    under = rss[attacked]
    half = len(under) // 2

    def rates(f):
        return {"median": np.median(f, 0).tolist(), "p5": np.percentile(f, 5, 0).tolist(),
                "seconds_at_zero": (f == 0).sum(0).tolist()} if len(f) else None

    return {"seconds": seconds, "calm_seconds": calm, "samples": samples,
            "rss_mib": {"calm_max": float(rss[~attacked].max()) if (~attacked).any() else None,
                        "attacked_first_half_max": float(under[:half].max()) if half else None,
                        "attacked_second_half_max": float(under[half:].max()) if half else None,
                        "max": float(rss.max())},
            "good_viewer_fps": {"calm": rates(fps[~attacked]), "attacked": rates(fps[attacked])},
            "encoder_survived": all(s["encoder_alive"] for s in samples)}


def plot(result: dict, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = [s["t"] for s in result["samples"]]
    fig, (a, b) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    a.plot(t, [s["rss_mib"] for s in result["samples"]])
    a.set_ylabel("encoder RSS (MiB)")
    a.set_ylim(bottom=0)
    for i in range(2):
        b.plot(t, [s["fps"][i] for s in result["samples"]], label=f"good viewer {i + 1}", lw=0.8)
    b.set_ylabel("frames received per second")
    b.set_xlabel(f"seconds (hostile clients and renderers from {result['calm_seconds']:g} s on)")
    for ax in (a, b):
        ax.axvline(result["calm_seconds"], color="red", lw=0.8, ls="--")
    b.set_ylim(bottom=0)
    b.legend()
    fig.suptitle("encoder soak: memory and good viewers' frame rate beside hostile peers")
    fig.tight_layout()
    fig.savefig(out / "soak.png", dpi=110)


# -- the hostile side (its own process, as an attacker would be) ------------------------------------------

async def hostile(port: int) -> None:
    url = f"ws://127.0.0.1:{port}"
    rng = random.Random(0)
    async with ClientSession() as http:
        async def forever(act):
            while True:
                try:
                    await act()
                except (TimeoutError, OSError, RuntimeError, ValueError):
                    await asyncio.sleep(0.2)

        async def flood():
            async with http.ws_connect(f"{url}/session") as ws:
                await ws.send_str(hello())
                head, tail = pose(123456789).split("123456789", 1)
                seq = 0
                while not ws.closed:
                    for _ in range(100):
                        await ws.send_str(f"{head}{seq}{tail}")
                        seq += 1
                    await asyncio.sleep(0.01)  # ~10k poses/s

        async def stuck():
            ws = await http.ws_connect(f"{url}/session")
            await ws.send_str(hello())
            ws._response.connection.transport.pause_reading()
            while not ws.closed and not ws._response.connection.transport.is_closing():
                await asyncio.sleep(1.0)
            await asyncio.sleep(1.0)

        async def silent():
            socks = [await http.ws_connect(f"{url}/session") for _ in range(20)]
            await asyncio.sleep(12.0)
            for s in socks:
                await s.close()

        async def garbage():
            async with http.ws_connect(f"{url}/session") as ws:
                await ws.send_str(hello())
                for _ in range(200):
                    m = json.loads(rng.choice([hello(), pose(rng.randrange(1 << 40))]))
                    key = rng.choice(list(m))
                    m[key] = rng.choice([None, -1, 1e308, "x" * 50, [[]], {"a": [1] * 30}, True])
                    await ws.send_str(json.dumps(m))
                    await ws.send_bytes(rng.randbytes(rng.randrange(1, 2000)))
                    await asyncio.sleep(0.05)

        async def churn():
            async with http.ws_connect(f"{url}/session") as ws:
                await ws.send_str(hello(rng.choice([80, 160, 320])))
                await asyncio.sleep(0.2)

        async def mute_renderer():
            async with http.ws_connect(f"{url}/renderers", headers={"Authorization": f"Bearer {RTOKEN}"}) as ws:
                async for _ in ws:  # reads its requests, never answers
                    pass

        async def garbage_renderer():
            async with http.ws_connect(f"{url}/renderers", headers={"Authorization": f"Bearer {RTOKEN}"}) as ws:
                await asyncio.sleep(2.0)
                await ws.send_bytes(b"IXRF" + rng.randbytes(rng.randrange(0, 100)))
                await ws.receive(timeout=5)

        await asyncio.gather(*(forever(a) for a in (flood, stuck, silent, garbage, churn, mute_renderer,
                                                      garbage_renderer)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=660.0, help="in all (default: 60 calm, then 10 minutes)")
    ap.add_argument("--calm", type=float, default=60.0, help="seconds of good viewers alone first")
    ap.add_argument("--out", default="bench-out/soak")
    ap.add_argument("--hostile", type=int, metavar="PORT", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.hostile:
        asyncio.run(hostile(a.hostile))
        return 0
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    result = asyncio.run(soak(a.seconds, a.calm))
    (out / "soak.json").write_text(json.dumps(result, indent=1))
    plot(result, out)
    brief = {k: v for k, v in result.items() if k != "samples"}
    print(json.dumps(brief, indent=1))
    return 0 if result["encoder_survived"] else 1


if __name__ == "__main__":
    sys.exit(main())
