"""The encoder and renderer daemons over real loopback sockets, with real H.264."""

import asyncio
import json

import numpy as np
import pytest
from aiohttp import ClientSession, WSMsgType

from instantxr.encoder import protocol as p
from instantxr.encoder.server import SessionConfig, serve
from instantxr.encoder.video import H264Decoder
from instantxr.renderer.camera import Intrinsics, gl_projection, look_at
from instantxr.renderer.daemon import Daemon, PatternBackend

TOKEN, RTOKEN = "session-token", "renderer-token"


def col(m) -> list:
    return np.asarray(m).T.reshape(-1).tolist()


def hello(token=TOKEN) -> str:
    proj = col(gl_projection(Intrinsics(80.0, 80.0, 80.0, 60.0, 160, 120), 0.1, 100.0))
    return json.dumps({"type": "hello", "version": 1, "token": token,
                       "eyes": [{"viewport": [0, 0, 160, 120], "projection": proj},
                                {"viewport": [160, 0, 160, 120], "projection": proj}]})


def pose(seq: int, yaw: float = 0.0) -> str:
    c, s = np.cos(yaw), np.sin(yaw)
    eyes = []
    for dx in (-0.032, 0.032):
        m = look_at((dx, 1.6, 0.0), (dx - s, 1.6, -c))
        eyes.append(col(m))
    return json.dumps({"type": "pose", "seq": seq, "t": 1000.0 + seq, "eyes": eyes})


class Stack:
    """An encoder and renderer daemons in this event loop, on a free loopback port."""

    def __init__(self, port: int, renderers: int = 2, median_ms: float = 15.0, **cfg):
        self.port, self.n, self.median_ms = port, renderers, median_ms
        self.cfg = SessionConfig(**{"token": TOKEN, "renderer_token": RTOKEN, "eye_width": 160, "fps": 30.0, **cfg})
        self.stops, self.tasks = [], []

    async def __aenter__(self):
        self.runner = await serve(self.cfg, "127.0.0.1", self.port, asyncio.Event())
        for i in range(self.n):
            await self.add_renderer(seed=i)
        return self

    async def add_renderer(self, seed=0, backend=None):
        stop = asyncio.Event()
        backend = backend or PatternBackend(self.median_ms, 0.2, seed)
        d = Daemon(backend, f"ws://127.0.0.1:{self.port}/renderers", RTOKEN)
        self.stops.append(stop)
        self.tasks.append(asyncio.create_task(d.run(stop)))

    async def status(self, http):
        async with http.get(f"http://127.0.0.1:{self.port}/status", headers={"Authorization": f"Bearer {TOKEN}"}) as r:
            return await r.json()

    async def __aexit__(self, *exc):
        for s in self.stops:
            s.set()
        await asyncio.gather(*self.tasks, return_exceptions=True)
        await self.runner.cleanup()


async def status_until(stack, http, what, budget: float = 30.0) -> dict:
    """Polls /status until `what(status)` holds (a budget, not a wait: it returns as soon as it does)."""
    end = asyncio.get_running_loop().time() + budget
    while not what(s := await stack.status(http)):
        assert asyncio.get_running_loop().time() < end, f"status never got there: {s}"
        await asyncio.sleep(0.02)
    return s


async def watch(http, port, seconds: float, turn: float = 0.0, token=TOKEN, frames: int | None = None,
                until=None, on_packet=None):
    """A client: hello, poses at 100 Hz, collect what comes back for `seconds`, or, given `frames`, until that
    many video packets have come, or, given `until(packets, texts)`, until it is true (`seconds` is then only
    the budget: a loaded machine takes longer, no test fails for it). `on_packet(n)` runs at each packet."""
    if frames is not None:
        until = lambda packets, texts: len(packets) >= frames  # noqa: E731
    packets, texts = [], []
    async with http.ws_connect(f"ws://127.0.0.1:{port}/session") as ws:
        await ws.send_str(hello(token))

        async def send_poses():
            for seq in range(int(seconds * 100)):
                await ws.send_str(pose(seq, turn * seq / (seconds * 100)))
                await asyncio.sleep(0.01)

        sender = asyncio.create_task(send_poses())
        end = asyncio.get_running_loop().time() + seconds
        while (left := end - asyncio.get_running_loop().time()) > 0:
            try:
                msg = await ws.receive(timeout=left)
            except TimeoutError:
                break
            if msg.type == WSMsgType.BINARY:
                packets.append(p.decode_video(msg.data))
                if on_packet:
                    on_packet(len(packets))
            elif msg.type == WSMsgType.TEXT:
                texts.append(json.loads(msg.data))
            else:
                break
            if until and until(packets, texts):
                break
        sender.cancel()
    return packets, texts


@pytest.fixture
def port():
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_stereo_stream_decodes_in_order(port):
    async def run():
        async with Stack(port, renderers=2) as stack, ClientSession() as http:
            packets, texts = await watch(http, port, 60.0, frames=31)
            return packets, texts, await stack.status(http)

    packets, texts, status = asyncio.run(run())
    assert texts[0]["type"] == "config" and texts[0]["width"] == 320 and texts[0]["codec"].startswith("avc1.")
    assert len(packets) > 30, status
    idx = [pk[0] for pk in packets]
    assert all(a < b for a, b in zip(idx, idx[1:], strict=False))
    assert packets[0][1]  # the first packet a client gets is a key frame
    dec = H264Decoder()
    frames = [f for pk in packets for f in dec.decode(pk[4])]
    assert len(frames) == len(packets) and frames[-1].shape == (120, 320, 3)
    left, right = frames[-1][:, :160, 1].mean(), frames[-1][:, 160:, 1].mean()
    assert abs(left - 60) < 12 and abs(right - 210) < 12  # each eye's own image, side by side
    seq, client_ms = packets[-1][2], packets[-1][3]
    assert client_ms == 1000.0 + seq  # the client clock of the pose the frame was rendered for


def test_bad_token_and_bad_messages(port):
    async def run():
        async with Stack(port, renderers=1), ClientSession() as http:
            async with http.ws_connect(f"ws://127.0.0.1:{port}/session") as ws:
                await ws.send_str(hello("wrong"))
                bad = json.loads((await ws.receive()).data)
                closed = (await ws.receive()).type
            async with http.ws_connect(f"ws://127.0.0.1:{port}/session") as ws:
                await ws.send_str(pose(0))  # before hello
                first = json.loads((await ws.receive()).data)
            async with http.ws_connect(f"ws://127.0.0.1:{port}/session?token={TOKEN}") as ws:
                replies = []
                rng = np.random.default_rng(0)
                for _ in range(3):  # random bytes as binary messages
                    await ws.send_bytes(rng.bytes(int(rng.integers(1, 4000))))
                for junk in ["{", '{"type": "pose", "seq": 1, "t": 0, "eyes": [[NaN]]}', "x" * 20000]:
                    await ws.send_str(junk)
                for _ in range(5):
                    replies.append(json.loads((await ws.receive()).data))
                oversized = (await ws.receive()).type  # over the message limit: disconnected
            packets, _ = await watch(http, port, 60.0, frames=6)  # the server still serves everyone else
            return bad, closed, first, replies, oversized, packets

    bad, closed, first, replies, oversized, packets = asyncio.run(run())
    assert bad["code"] == "bad-token" and closed in (WSMsgType.CLOSE, WSMsgType.CLOSED)
    assert first["code"] == "hello-first"
    assert [r["code"] for r in replies] == ["bad-message"] * 5
    assert oversized in (WSMsgType.CLOSE, WSMsgType.CLOSED, WSMsgType.ERROR)
    assert len(packets) > 5


def test_wrong_renderer_token_is_refused(port):
    async def run():
        async with Stack(port, renderers=0), ClientSession() as http:
            with pytest.raises(Exception, match="401"):
                async with http.ws_connect(f"ws://127.0.0.1:{port}/renderers",
                                           headers={"Authorization": "Bearer nope"}):
                    pass

    asyncio.run(run())


def test_a_renderer_dies_mid_stream_and_another_joins(port):
    async def run():
        async with Stack(port, renderers=2) as stack, ClientSession() as http:
            def chaos(n: int):
                if n == 5:
                    stack.stops[0].set()  # renderer 0 leaves mid-stream
                elif n == 15:
                    asyncio.ensure_future(stack.add_renderer(seed=7))  # a new one joins

            packets, _ = await watch(http, port, 60.0, frames=40, on_packet=chaos)
            return packets, await stack.status(http)

    packets, status = asyncio.run(run())
    idx = [pk[0] for pk in packets]
    assert len(packets) == 40, "the stream went on through a renderer leaving and another joining"
    assert all(a < b for a, b in zip(idx, idx[1:], strict=False))
    assert status["renderers"] == 2


def test_a_flood_of_poses_and_a_client_killed_mid_frame(port):
    async def run():
        async with Stack(port, renderers=2) as stack, ClientSession() as http:
            ws = await http.ws_connect(f"ws://127.0.0.1:{port}/session")
            await ws.send_str(hello())
            for seq in range(2000):  # 1000 poses per second for 2 s, as fast as the socket takes them
                await ws.send_str(pose(seq))
                if seq % 100 == 0:
                    await asyncio.sleep(0.1)
            await ws.receive()  # config
            await ws.receive()  # a frame is on its way
            ws._response.connection.transport.abort()  # the client vanishes without a close
            await asyncio.sleep(0.5)
            after_kill = await stack.status(http)
            packets, _ = await watch(http, port, 60.0, frames=11)  # the session serves the next client
            return after_kill, packets, await stack.status(http)

    after_kill, packets, status = asyncio.run(run())
    assert after_kill["clients"] == 0
    assert len(packets) > 10 and status["renderers"] == 2


def test_a_renderer_sending_garbage_is_disconnected_and_the_rest_go_on(port):
    async def run():
        async with Stack(port, renderers=1) as stack, ClientSession() as http:
            rogue = await http.ws_connect(f"ws://127.0.0.1:{port}/renderers",
                                          headers={"Authorization": f"Bearer {RTOKEN}"})
            await rogue.send_bytes(b"IXRF" + bytes(10))  # a truncated response
            closed = (await rogue.receive(timeout=5)).type
            packets, _ = await watch(http, port, 60.0, frames=6)
            return closed, packets, await stack.status(http)

    closed, packets, status = asyncio.run(run())
    assert closed in (WSMsgType.CLOSE, WSMsgType.CLOSED) and status["renderers"] == 1 and len(packets) > 5


def test_tls_when_given_a_certificate(port, tmp_path):
    import shutil
    import ssl
    import subprocess

    if shutil.which("openssl") is None:
        pytest.skip("openssl is not installed: no certificate to test TLS with")
    cert, key = tmp_path / "cert.pem", tmp_path / "key.pem"
    subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1", "-subj", "/CN=127.0.0.1",
                    "-addext", "subjectAltName=IP:127.0.0.1", "-keyout", str(key), "-out", str(cert)],
                   check=True, capture_output=True)

    async def run():
        runner = await serve(SessionConfig(TOKEN, RTOKEN, eye_width=160), "127.0.0.1", port, asyncio.Event(),
                             str(cert), str(key))
        try:
            ctx = ssl.create_default_context(cafile=str(cert))
            async with ClientSession() as http, http.ws_connect(f"wss://127.0.0.1:{port}/session", ssl=ctx) as ws:
                await ws.send_str(hello())
                return json.loads((await ws.receive()).data)
        finally:
            await runner.cleanup()

    assert asyncio.run(run())["type"] == "config"


def test_debug_overlay_draws_into_a_copy():
    from instantxr.encoder.scheduler import _Frame
    from instantxr.encoder.server import draw_overlay

    frame = _Frame(12, 3, 0.0, 0.0, set(), np.zeros((48, 320, 3), np.uint8), np.zeros((48, 320), np.float16),
                   render_ms=41.0)
    img = draw_overlay(frame)
    assert img[:24, :200].max() > 0 and frame.rgb.max() == 0  # text top left; the frame itself untouched


def test_the_renderers_scene_says_where_a_desktop_viewer_starts(port):
    """The encoder has no scene: a renderer tells it the start view when it joins. A client watching before
    any renderer is sent the config again; one arriving later has it at once; a malformed header is ignored."""
    start = {"position": [0.5, 1.2, -0.25], "yaw": 0.75, "pitch": -0.125}

    async def run():
        async with Stack(port, renderers=0) as stack, ClientSession() as http:
            started = lambda packets, texts: any("start" in t for t in texts if t["type"] == "config")  # noqa: E731
            early = asyncio.create_task(watch(http, port, 30.0, until=started))
            await status_until(stack, http, lambda s: s["clients"] == 1)
            url = f"ws://127.0.0.1:{port}/renderers"
            bad = {"Authorization": f"Bearer {RTOKEN}", p.START_HEADER: "1,2,nan,0"}
            async with http.ws_connect(url, headers=bad):
                await status_until(stack, http, lambda s: s["renderers"] == 1)
            await status_until(stack, http, lambda s: s["renderers"] == 0)
            backend = PatternBackend(10.0)
            backend.start = start
            stop = asyncio.Event()
            stack.stops.append(stop)
            stack.tasks.append(asyncio.create_task(Daemon(backend, url, RTOKEN).run(stop)))
            _, early_texts = await early
            _, late_texts = await watch(http, port, 30.0, until=lambda packets, texts: bool(texts))
            return early_texts, late_texts

    early, late = asyncio.run(run())
    configs = [t for t in early if t["type"] == "config"]
    assert "start" not in configs[0] and configs[-1]["start"] == start, configs
    assert late[0]["type"] == "config" and late[0]["start"] == start
    assert p.parse_start(p.start_header(start)) == start
    with pytest.raises(p.ProtocolError, match="five finite numbers"):
        p.parse_start("1,2,3,inf,0")


@pytest.mark.parametrize("through", ["x264-params", "codec fields alone"])
def test_the_stream_says_how_its_colours_were_made(through):
    """Without colour signalling a browser assumes BT.709 and greens come out 15% dark. NVENC takes no
    x264-params: the codec context's own colour fields must say it too (checked here on libx264 with its
    x264-params removed, as NVENC has none; no GPU here to run NVENC itself)."""
    import av

    from instantxr.encoder.video import H264Encoder

    enc = H264Encoder(64, 48, codec="libx264")
    if through != "x264-params":
        enc.ctx.options = {"preset": "ultrafast", "tune": "zerolatency"}
    data, key = enc.encode(np.zeros((48, 64, 3), np.uint8), key=True)
    dec = av.CodecContext.create("h264", "r")
    assert key and dec.decode(av.Packet(data)) + dec.decode(None)
    assert (dec.color_primaries, dec.color_trc, dec.colorspace, dec.color_range) == (1, 13, 6, 1)


def test_healthz_says_the_pace_the_operator_scales_renderers_by(port):  # noqa: F811
    """The operator's autoscaler reads /healthz (no token): the delivered fps and each frame's render work,
    summed over its eyes. Renderers of a known speed (40 ms an eye, stereo: 80 ms a frame) are measured as
    such, and a stream with nobody watching delivers nothing."""

    async def run():
        async with Stack(port, renderers=2, median_ms=40.0) as stack, ClientSession() as http:
            async def health():
                async with http.get(f"http://127.0.0.1:{port}/healthz") as r:
                    return await r.json()

            before = await health()
            await watch(http, port, 30.0, until=lambda packets, texts: len(packets) >= 20)
            return before, await health(), stack

    before, during, _ = asyncio.run(run())
    assert before["delivered_fps"] == 0 and before["frame_work_ms"] == 0
    # PatternBackend sleeps its median times a lognormal jitter (sigma 0.2): the median stays 80 ms
    assert 65 <= during["frame_work_ms"] <= 110 and during["delivered_fps"] > 0, during
