"""Session rules between several viewers, over real loopback sockets with real H.264: who shapes the
stream, whose pose a frame shows, per-frame timings, and the end of a session."""

import asyncio
import json

from aiohttp import ClientSession, WSMsgType
from test_stream import TOKEN, Stack, col, port, pose  # noqa: F401 (port is a fixture)

from instantxr.encoder import protocol as p
from instantxr.encoder.server import SESSION_ENDED
from instantxr.encoder.video import H264Decoder
from instantxr.renderer.camera import Intrinsics, gl_projection


def hello(eyes: int, stats: bool = False) -> str:
    proj = col(gl_projection(Intrinsics(80.0, 80.0, 80.0, 60.0, 160, 120), 0.1, 100.0))
    return json.dumps({"type": "hello", "version": 1, "token": TOKEN, "stats": stats,
                       "eyes": [{"viewport": [0, 0, 160, 120], "projection": proj}] * eyes})


async def collect(ws, seconds: float, seq0: int = 0, send: bool = True, t0: float = 1000.0):
    """Send poses at 100 Hz (client clock t0 + seq) and gather what comes back."""
    packets, texts = [], []
    loop = asyncio.get_running_loop()
    end, seq = loop.time() + seconds, seq0
    while loop.time() < end:
        if send:
            m = json.loads(pose(seq))
            m["t"] = t0 + seq
            await ws.send_str(json.dumps(m))
            seq += 1
        try:
            msg = await ws.receive(timeout=0.01)
        except TimeoutError:
            continue
        if msg.type == WSMsgType.BINARY:
            packets.append(p.decode_video(msg.data))
        elif msg.type == WSMsgType.TEXT:
            texts.append(json.loads(msg.data))
            if texts[-1]["type"] == "config":
                packets.clear()  # what came before was the previous stream's
    return packets, texts


def test_a_lone_viewer_reshapes_the_stream_and_a_joining_viewer_does_not(port):  # noqa: F811
    async def run():
        async with Stack(port, renderers=1), ClientSession() as http:
            async with http.ws_connect(f"ws://127.0.0.1:{port}/session") as a:
                await a.send_str(hello(1))
                mono = await collect(a, 1.0)
                await a.send_str(hello(2))  # the page entered VR
                stereo = await collect(a, 1.5, seq0=1000)
                async with http.ws_connect(f"ws://127.0.0.1:{port}/session") as b:
                    await b.send_str(hello(1))
                    joined = json.loads((await b.receive()).data)
            return mono, stereo, joined

    (mono_p, mono_t), (st_p, st_t), joined = asyncio.run(run())
    assert mono_t[0]["eyes"] == 1 and mono_t[0]["width"] == 160 and len(mono_p) > 5
    cfg = [t for t in st_t if t["type"] == "config"]
    assert cfg and cfg[0]["eyes"] == 2 and cfg[0]["width"] == 320 and len(cfg[0]["projections"]) == 2
    idx = [pk.index for pk in mono_p + st_p]
    assert all(a < b for a, b in zip(idx, idx[1:], strict=False)), "one increasing sequence across the change"
    assert st_p and st_p[0].key, "the new shape starts with a key frame"
    dec = H264Decoder()
    frames = [f for pk in st_p for f in dec.decode(pk.payload)]
    assert frames and frames[-1].shape == (120, 320, 3)
    assert joined["type"] == "config" and joined["eyes"] == 2, "a second viewer joins the stream as it is"


def test_frames_say_whose_pose_they_show_and_stats_clients_get_stage_timings(port):  # noqa: F811
    async def run():
        async with Stack(port, renderers=2), ClientSession() as http:
            async with http.ws_connect(f"ws://127.0.0.1:{port}/session") as a, \
                    http.ws_connect(f"ws://127.0.0.1:{port}/session") as b:
                await a.send_str(hello(2, stats=True))
                await b.send_str(hello(2))
                # a drives with sequence numbers far above b's: b's own low numbers must still count
                a_seen = await collect(a, 1.5, seq0=5000, t0=0.0)
                b_task = asyncio.create_task(collect(b, 1.5, seq0=0, t0=1e6))
                a_after = await collect(a, 1.5, send=False)
                return a_seen, await b_task, a_after

    (a_p, a_t), (b_p, _), (a2_p, a2_t) = asyncio.run(run())
    assert a_p and all(pk.own for pk in a_p if pk.client_ms < 1e6), "a's frames are marked as a's"
    b_own = [pk for pk in b_p if pk.own]
    assert b_own and all(pk.client_ms >= 1e6 for pk in b_own), "b took over with its own (lower) sequence"
    assert any(not pk.own and pk.client_ms >= 1e6 for pk in a2_p), "a sees b's frames, not marked as its own"
    timing = [t for t in a_t + a2_t if t["type"] == "timing"]
    assert len(timing) >= len(a_p) - 2
    t = timing[-1]
    assert t["sent"] >= t["arrival"] > 1.7e12, "epoch milliseconds"
    assert min(t[k] for k in ("queue_ms", "render_ms", "renderer_ms", "reorder_ms", "encode_ms")) >= 0
    assert t["render_ms"] >= t["renderer_ms"] * 0.99, "the round trip includes the renderer's own time"


def test_viewers_hear_that_the_session_ended(port):  # noqa: F811
    async def run():
        stack = Stack(port, renderers=1)
        await stack.__aenter__()
        async with ClientSession() as http, http.ws_connect(f"ws://127.0.0.1:{port}/session") as ws:
            await ws.send_str(hello(2))
            await collect(ws, 0.5)
            closing = asyncio.create_task(stack.__aexit__(None, None, None))
            texts = []
            while (msg := await ws.receive(timeout=10)).type in (WSMsgType.TEXT, WSMsgType.BINARY):
                if msg.type == WSMsgType.TEXT:
                    texts.append(json.loads(msg.data))
            await closing
            return texts, ws.close_code

    texts, code = asyncio.run(run())
    assert any(t.get("code") == "session-ended" for t in texts)
    assert code == SESSION_ENDED


def test_a_key_frame_asked_for_within_a_second_of_the_last_comes_when_the_second_is_over():
    """Before: a request inside a viewer's one-key-a-second limit was dropped, and the client does not ask
    twice, so its picture froze for good (seen in the browser tests under load: frames sent, none shown)."""
    from test_stream import RTOKEN

    from instantxr.encoder.outbox import Outbox
    from instantxr.encoder.server import Session, SessionConfig, Viewer

    now = [100.0]

    async def send(msg):
        pass

    s = Session(SessionConfig(TOKEN, RTOKEN, eye_width=160), clock=lambda: now[0])
    v = s.viewers["ws"] = Viewer("ws", Outbox(send, lambda: None), s.cfg)
    s.want_key = False
    s.receive(v, '{"type": "keyframe"}')
    assert s.want_key, "the first request is granted at once"
    s.want_key = False  # the next frame was encoded as a key frame
    now[0] += 0.3
    s.receive(v, '{"type": "keyframe"}')
    s.grant_keys()
    assert not s.want_key, "a second request within the second waits"
    now[0] += 0.71
    s.grant_keys()  # what the stream does before each frame
    assert s.want_key, "and is granted once the second is over"
    s.want_key = False
    now[0] += 5.0
    s.grant_keys()
    assert not s.want_key, "once"


def test_the_renderer_count_follows_its_file_and_a_bad_one_changes_nothing(port, tmp_path):  # noqa: F811
    """Under Kubernetes the operator writes spec.renderers into a mounted ConfigMap; the encoder re-reads it,
    so "N of M" follows a scaled session without the restart an argument would need. A file that is not a
    count (half-written, garbage) leaves the last count, and the stream goes on."""
    count = tmp_path / "renderers-expected"
    count.write_text("2\n")

    async def run():
        async with Stack(port, renderers=1, renderers_expected_file=str(count), expected_poll_s=0.05), \
                ClientSession() as http, http.ws_connect(f"ws://127.0.0.1:{port}/session") as ws:
            await ws.send_str(hello(1))
            seen = []
            for text in ("3", "many", "-1", "9" * 40, "5"):
                _, texts = await collect(ws, 0.5, seq0=100 * len(seen))
                seen.append([t["expected"] for t in texts if t["type"] == "renderers"])
                count.write_text(text)
            packets, texts = await collect(ws, 0.5, seq0=1000)
            seen.append([t["expected"] for t in texts if t["type"] == "renderers"])
            return seen, packets

    seen, packets = asyncio.run(run())
    assert seen[0] and seen[0][-1] == 2 and seen[1][-1] == 3, seen
    assert not seen[2] and not seen[3] and not seen[4], f"a file that is not a count 0..1024 changes nothing: {seen}"
    assert seen[5] == [5] and packets, seen
