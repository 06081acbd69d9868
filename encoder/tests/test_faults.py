"""Peers that misbehave: a viewer that stops reading, a renderer that never answers or breaks, a pose flood,
sockets that never say hello, odd stream shapes, missing tokens. In every test a good viewer keeps being
served: it must receive a number of new frames after the fault has taken hold (counted, not timed)."""

import asyncio
import json
import os
import subprocess
import sys

import numpy as np
import pytest
from aiohttp import ClientSession, WSMsgType
from test_stream import RTOKEN, TOKEN, Stack, col, hello, port, pose  # noqa: F401 (port is a fixture)

from instantxr.encoder import protocol as p
from instantxr.encoder.server import SESSION
from instantxr.renderer.camera import Intrinsics, gl_projection
from instantxr.renderer.daemon import Daemon, PatternBackend


class NoiseBackend(PatternBackend):
    """Frames of noise: H.264 cannot shrink them, so a viewer that stops reading fills its buffers in a
    second or two instead of minutes."""

    def render(self, r):
        rgb, depth, gl, nerf, rays = super().render(r)
        return self.rng.integers(0, 256, len(rgb), np.uint8).tobytes(), depth, gl, nerf, rays


async def until(check, what: str, steps: int = 400, dt: float = 0.05):
    """Poll `check` (sync or async) until true, at most `steps` times."""
    for _ in range(steps):
        ok = check()
        if asyncio.iscoroutine(ok):
            ok = await ok
        if ok:
            return
        await asyncio.sleep(dt)
    raise AssertionError(f"never happened: {what}")


class Viewer:
    """A well-behaved viewer: hello, poses at 100 Hz, counts the video packets it gets."""

    def __init__(self, http, at: int):
        self.http, self.port = http, at
        self.packets: list[p.VideoPacket] = []
        self.texts: list[dict] = []

    async def __aenter__(self):
        self.ws = await self.http.ws_connect(f"ws://127.0.0.1:{self.port}/session")
        await self.ws.send_str(hello())
        self.tasks = [asyncio.create_task(self._send()), asyncio.create_task(self._receive())]
        return self

    async def _send(self):
        seq = 0
        while True:
            await self.ws.send_str(pose(seq))
            seq += 1
            await asyncio.sleep(0.01)

    async def _receive(self):
        async for msg in self.ws:
            if msg.type == WSMsgType.BINARY:
                self.packets.append(p.decode_video(msg.data))
            elif msg.type == WSMsgType.TEXT:
                self.texts.append(json.loads(msg.data))

    async def frames(self, n: int, what: str, steps: int = 600):
        """Wait for n more packets than it has now; they must be in strictly increasing order."""
        have = len(self.packets)
        await until(lambda: len(self.packets) >= have + n, f"{n} frames for the good viewer {what}", steps)
        idx = [pk.index for pk in self.packets]
        assert all(a < b for a, b in zip(idx, idx[1:], strict=False))

    async def __aexit__(self, *exc):
        for t in self.tasks:
            t.cancel()
        await asyncio.gather(*self.tasks, return_exceptions=True)
        await self.ws.close()


def session_of(stack):
    return stack.runner.app[SESSION]


def test_a_viewer_that_stops_reading_loses_frames_alone_and_is_cut_off(port):  # noqa: F811
    """Before: the stream awaited each viewer's send in turn, so one full socket froze every viewer and the
    encoder's queue grew ~30 MB/s. Now its frames are dropped, the others go on, and once a write has been
    stuck for send_timeout its transport is aborted."""

    async def run():
        async with Stack(port, renderers=0, send_timeout=2.0) as stack, ClientSession() as http:
            for seed in range(2):
                d = Daemon(NoiseBackend(10.0, 0.0, seed), f"ws://127.0.0.1:{port}/renderers", RTOKEN)
                stack.stops.append(asyncio.Event())
                stack.tasks.append(asyncio.create_task(d.run(stack.stops[-1])))
            session = session_of(stack)
            async with Viewer(http, port) as good:
                await good.frames(5, "at the start")
                stuck = await http.ws_connect(f"ws://127.0.0.1:{port}/session")
                await stuck.send_str(hello())
                stuck._response.connection.transport.pause_reading()  # a headset out of Wi-Fi range
                await until(lambda: any(v.dropped for v in session.viewers.values()), "the stuck viewer dropping")
                await good.frames(30, "while the other viewer is stuck")
                await until(lambda: len(session.viewers) == 1, "the stuck viewer cut off")
                await good.frames(10, "after the stuck viewer is gone")
                (kept,) = session.viewers.values()  # the good viewer's side of the session
                stuck._response.connection.transport.abort()
                return kept.dropped

    assert asyncio.run(run()) == 0, "the good viewer lost frames because of the stuck one"


def test_a_renderer_that_never_answers_is_worked_around(port):  # noqa: F811
    """Before: until three latencies were known a frame's deadline was infinite, so a renderer that never
    answered (a hung GPU thread behind a daemon that still answers pings) held the stream at 0 fps while
    the reorder buffer grew without bound. Now its frames are given up at a finite deadline, it gets no new
    work, and the frames it held for later are reissued to the renderer that works."""

    async def run():
        async with Stack(port, renderers=0, first_frame_s=1.0) as stack, ClientSession() as http:
            mute = await http.ws_connect(f"ws://127.0.0.1:{port}/renderers",
                                         headers={"Authorization": f"Bearer {RTOKEN}"})  # reads, never answers
            session = session_of(stack)
            await until(lambda: len(session.renderers) == 1, "the mute renderer joined")
            await stack.add_renderer(seed=1)
            await until(lambda: len(session.renderers) == 2, "the good renderer joined")
            async with Viewer(http, port) as good:
                await good.frames(30, "beside a renderer that never answers")
                s = session.scheduler
                stalled = [rid for rid in session.renderers if s.stalled(rid)]
                await mute.close()
                return stalled, s.expired

    stalled, expired = asyncio.run(run())
    assert len(stalled) == 1 and expired >= 1


def test_a_stream_reshaped_with_a_mute_renderer_still_moves_on(port):  # noqa: F811
    """A re-shape starts a new scheduler: it keeps the renderers' pace instead of waiting first_frame_s."""

    async def run():
        async with Stack(port, renderers=1, first_frame_s=1e6) as stack, ClientSession() as http:
            session = session_of(stack)
            async with Viewer(http, port) as good:
                await good.frames(10, "before the re-shape")
                mute = await http.ws_connect(f"ws://127.0.0.1:{port}/renderers",
                                             headers={"Authorization": f"Bearer {RTOKEN}"})
                await until(lambda: len(session.renderers) == 2, "the mute renderer joined")
                s = session.scheduler
                await until(lambda: any(s.stalled(r) for r in session.renderers), "the mute renderer stalled")
                proj = col(gl_projection(Intrinsics(80.0, 80.0, 80.0, 60.0, 160, 120), 0.1, 100.0))
                await good.ws.send_str(json.dumps({"type": "hello", "version": 1, "token": TOKEN,
                                                   "eyes": [{"viewport": [0, 0, 160, 100], "projection": proj}]}))
                await good.frames(20, "after the re-shape")
                s = session.scheduler
                assert session.shape == (100, 160) and any(s.stalled(r) for r in session.renderers)
                await mute.close()

    asyncio.run(run())


def test_a_renderer_socket_that_breaks_mid_request_does_not_stop_the_stream(port):  # noqa: F811
    """Before: tick() awaited each request's send unguarded, so a write to a closing renderer socket ended
    the task that issues frames while /status stayed healthy."""

    async def run():
        async with Stack(port, renderers=1) as stack, ClientSession() as http:
            session = session_of(stack)
            async with Viewer(http, port) as good:
                await good.frames(5, "at the start")
                for _ in range(5):
                    rogue = await http.ws_connect(f"ws://127.0.0.1:{port}/renderers",
                                                  headers={"Authorization": f"Bearer {RTOKEN}"})
                    await until(lambda: len(session.renderers) == 2, "the rogue renderer joined")
                    await asyncio.sleep(0.1)  # it is given requests
                    rogue._response.connection.transport.abort()
                    await until(lambda: len(session.renderers) == 1, "the rogue renderer gone")
                await good.frames(20, "after renderers broke mid-request")

    asyncio.run(run())


FLOODER = """
import asyncio, sys
from aiohttp import ClientSession
from test_stream import hello, pose

async def main(port, n):
    async with ClientSession() as http, http.ws_connect(f"ws://127.0.0.1:{port}/session") as ws:
        await ws.send_str(hello())
        head, tail = pose(123456789, yaw=0.5).split("123456789", 1)  # formatted, not computed: a fast flood
        for seq in range(n):  # as fast as the socket takes them
            await ws.send_str(f"{head}{seq}{tail}")
        await ws.send_str(pose(n, yaw=0.75))  # the newest pose
        print("sent", flush=True)
        await asyncio.sleep(600)

asyncio.run(main(int(sys.argv[1]), int(sys.argv[2])))
"""


def test_a_pose_flood_is_rate_limited_and_the_newest_pose_wins(port):  # noqa: F811
    """Before: every message was decoded; 10k poses/s kept the encoder at 99% CPU, the other viewer got
    nothing and /status timed out. Now a viewer's messages past message_hz are not decoded; the newest one
    is kept and applied on the next tick. The flood comes from another process, as it would."""
    n = 30_000

    async def run():
        async with Stack(port, renderers=2, message_hz=200.0) as stack, ClientSession() as http:
            session = session_of(stack)
            loop = asyncio.get_running_loop()
            async with Viewer(http, port) as good:
                await good.frames(5, "at the start")
                t0 = loop.time()
                flood = await asyncio.create_subprocess_exec(
                    sys.executable, "-c", FLOODER, str(port), str(n), stdout=asyncio.subprocess.PIPE,
                    cwd=os.path.dirname(__file__))
                try:
                    await until(lambda: len(session.viewers) == 2, "the flooding viewer joined")
                    v = list(session.viewers.values())[1]  # joined second
                    await good.frames(20, "during the flood")
                    async with http.get(f"http://127.0.0.1:{port}/healthz") as r:
                        health = r.status
                    assert (await asyncio.wait_for(flood.stdout.readline(), 120)).strip() == b"sent"
                    await until(lambda: session.last_seq.get(v.ws) == n, "the newest pose applied")
                    return v.decoded, loop.time() - t0, health
                finally:
                    flood.kill()
                    await flood.wait()

    decoded, elapsed, health = asyncio.run(run())
    assert health == 200
    assert decoded < n / 4, f"{decoded} of {n} decoded in {elapsed:.1f} s"
    assert decoded <= 200.0 * elapsed + 50 + 2, "more decoded than the bucket allows"


def test_sockets_that_never_say_hello_are_closed_and_bounded(port):  # noqa: F811
    async def run():
        async with Stack(port, renderers=1, hello_timeout=0.5, max_waiting=8) as stack, ClientSession() as http:
            session = session_of(stack)
            async with Viewer(http, port) as good:
                await good.frames(3, "at the start")
                silent = [await http.ws_connect(f"ws://127.0.0.1:{port}/session") for _ in range(8)]
                with pytest.raises(Exception, match="503"):
                    await http.ws_connect(f"ws://127.0.0.1:{port}/session")
                closed = [(await ws.receive(timeout=5)) for ws in silent]
                await until(lambda: session.waiting == 0, "no socket left waiting")
                await good.frames(10, "beside silent sockets")
                for ws in silent:
                    await ws.close()
                return [json.loads(m.data)["code"] for m in closed if m.type == WSMsgType.TEXT]

    codes = asyncio.run(run())
    assert codes == ["hello-first"] * 8


def test_the_streams_shape_is_bounded(port):  # noqa: F811
    """Before: a 100 px wide viewport made the stream 640x52428 per eye (then a libx264 error), 640x8192
    was imposed on every later viewer, a width of 0.5 raised ZeroDivisionError."""
    proj = col(gl_projection(Intrinsics(80.0, 80.0, 80.0, 60.0, 160, 120), 0.1, 100.0))

    def shaped(w, h):
        return json.dumps({"type": "hello", "version": 1, "token": TOKEN,
                           "eyes": [{"viewport": [0, 0, w, h], "projection": proj}]})

    async def run():
        async with Stack(port, renderers=1) as stack, ClientSession() as http:
            session = session_of(stack)
            async with http.ws_connect(f"ws://127.0.0.1:{port}/session") as ws:
                out = []
                for w, h in [(0.5, 100), (100, 8192), (100, 390)]:
                    await ws.send_str(shaped(w, h))
                    out.append(json.loads((await ws.receive(timeout=5)).data))
                return out, session.shape

    (half, tall, portrait), shape = asyncio.run(run())
    assert half["code"] == "bad-message" and "1..8192" in half["message"]
    assert tall["code"] == "bad-message" and "aspect" in tall["message"]
    assert portrait["type"] == "config" and shape == (320, 160), "a tall window costs at most twice a square one"


def test_renderers_need_the_renderer_token_and_status_needs_a_token(port):  # noqa: F811
    """Before: with no renderer token configured (`instantxr encoder --token T`), anyone could join as a
    renderer and inject pixels; /status showed everyone's eye positions to anyone."""

    async def run():
        async with Stack(port, renderers=0, renderer_token="") as stack, ClientSession() as http:
            refused = []
            for headers in ({}, {"Authorization": "Bearer "}):
                async with http.get(f"http://127.0.0.1:{port}/renderers", headers=headers) as r:
                    refused.append(r.status)
            async with http.get(f"http://127.0.0.1:{port}/status") as r:
                anonymous = r.status
            async with http.get(f"http://127.0.0.1:{port}/healthz") as r:
                health = await r.json()
            return refused, anonymous, health, await stack.status(http)

    refused, anonymous, health, status = asyncio.run(run())
    assert refused == [401, 401] and anonymous == 401
    assert set(health) == {"ok", "clients", "renderers", "idle_seconds", "delivered_fps", "frame_work_ms"}
    assert "last_pose" in status


def test_the_encoder_command_refuses_to_start_without_tokens_and_never_prints_them(tmp_path):
    env = {k: v for k, v in os.environ.items() if not k.startswith("INSTANTXR_")}
    import socket

    with socket.socket() as so:
        so.bind(("127.0.0.1", 0))
        free = so.getsockname()[1]
    cmd = [sys.executable, "-m", "instantxr.encoder", "--port", str(free)]
    r = subprocess.run(cmd, env={**env, "INSTANTXR_TOKEN": "t"}, capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and r.stderr.strip().splitlines() == [
        "encoder: no token: set INSTANTXR_RENDERER_TOKEN or give a token file"]
    (tmp_path / "rt").write_text("renderer-secret\n")
    pr = subprocess.Popen([*cmd, "--renderer-token-file", str(tmp_path / "rt")], env={**env, "INSTANTXR_TOKEN": "s3"},
                          stderr=subprocess.PIPE, text=True)
    line = pr.stderr.readline()
    pr.terminate()
    pr.wait(timeout=10)
    assert line.startswith(f"encoder: serving http://127.0.0.1:{free}/") and "s3" not in line and "secret" not in line


def test_a_renderer_joining_and_leaving_in_a_loop_cuts_no_viewer_off(port):  # noqa: F811
    """Viewers are told how many renderers have joined (what the page says while it waits). That message may
    wait for room in a viewer's queue, unlike a config: a renderer that joins and leaves 100 times cuts no
    viewer off, not even one that has stopped reading, and the good viewer keeps its frames and ends up
    told the true count."""

    async def run():
        async with Stack(port, renderers=0, renderers_expected=2, send_timeout=60.0) as stack, \
                ClientSession() as http:
            stack.stops.append(asyncio.Event())
            noise = Daemon(NoiseBackend(10.0, 0.0, 0), f"ws://127.0.0.1:{port}/renderers", RTOKEN)
            stack.tasks.append(asyncio.create_task(noise.run(stack.stops[-1])))
            session = session_of(stack)
            await until(lambda: len(session.renderers) == 1, "the renderer joined")
            async with Viewer(http, port) as good:
                await good.frames(5, "at the start")
                slow = await http.ws_connect(f"ws://127.0.0.1:{port}/session")
                await slow.send_str(hello())
                slow._response.connection.transport.pause_reading()
                await until(lambda: any(v.dropped for v in session.viewers.values()), "the slow viewer's queue full")
                for _ in range(100):
                    ws = await http.ws_connect(f"ws://127.0.0.1:{port}/renderers",
                                               headers={"Authorization": f"Bearer {RTOKEN}"})
                    await ws.close()
                await good.frames(10, "after the renderer's loop")
                await until(lambda: len(session.renderers) == 1, "the flapping renderer gone")
                await good.frames(3, "once it is gone")
                viewers = len(session.viewers)
                slow._response.connection.transport.abort()
                told = [t for t in good.texts if t["type"] == "renderers"]
                return viewers, told

    viewers, told = asyncio.run(run())
    assert viewers == 2, "a renderer's comings and goings cut a viewer off"
    assert told[0] == {"type": "renderers", "joined": 1, "expected": 2}
    assert told[-1] == {"type": "renderers", "joined": 1, "expected": 2} and len(told) > 2
