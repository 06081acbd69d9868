"""The encoder (`instantxr encoder`): one session, its clients and its renderers, over aiohttp.

    GET  /             the web client's static files (web/), when present
    GET  /session      client WebSocket (token: ?token= or the hello message), client protocol
    GET  /renderers    renderer WebSocket (Authorization: Bearer RENDERER_TOKEN), renderer protocol
    GET  /status       JSON: clients, renderers, delivered fps, latency, frame counters, idle seconds

Data flows one way: the newest pose -> Scheduler (requests to renderers) -> responses ->
ReorderBuffer (strictly increasing indices, late frames dropped) -> H.264 -> every client.
The pure parts live in scheduler.py, reorder.py and protocol.py; this file only moves bytes.
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import itertools
import os
import ssl
import sys
import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from aiohttp import WSMsgType, web

from . import protocol as p
from .reorder import ReorderBuffer
from .scheduler import Scheduler, SchedulerConfig, View
from .video import H264Encoder

# the web client's files: beside the package in a checkout, where INSTANTXR_WEB says in an image
WEB = Path(os.environ.get("INSTANTXR_WEB", Path(__file__).resolve().parents[1] / "web"))


@dataclass
class SessionConfig:
    token: str
    renderer_token: str = ""
    eye_width: int = 640  # pixels per eye; the height follows the client's viewport aspect
    fps: float = 30.0
    mode: str = "frames"  # "frames" or "tiles"
    deadline_frames: float = 6.0
    preset: str = "ultrafast"
    crf: int = 23
    stereo: bool = True
    overlay: bool = False  # debug: frame index, pose sequence and render ms drawn into each frame
    start: dict | None = None  # where a desktop viewer starts: {"position": [3], "yaw": rad, "pitch": rad}


def token_ok(given: str | None, expected: str) -> bool:
    return bool(expected) and given is not None and hmac.compare_digest(given.encode(), expected.encode())


class Session:
    def __init__(self, cfg: SessionConfig):
        self.cfg = cfg
        self.clients: set[web.WebSocketResponse] = set()
        self.renderers: dict[str, web.WebSocketResponse] = {}
        self.scheduler: Scheduler | None = None
        self.reorder = ReorderBuffer()
        self.video: H264Encoder | None = None
        self.pose: p.Pose | None = None
        self.want_key = True
        self.t0 = time.monotonic()
        self.last_client = time.monotonic()
        self.sent: deque = deque(maxlen=512)  # (time sent, ms from pose arrival to packet sent, encoder ms)
        self.pose_arrival: dict[tuple, tuple] = {}  # (seq, client ms) -> (monotonic, epoch, client) arrival
        self.last_seq: dict[object, int] = {}  # client -> its newest pose sequence (sequences are per client)
        self.pose_times: deque = deque(maxlen=256)  # monotonic arrival of recent poses (the pose rate)
        self.stats_clients: set[web.WebSocketResponse] = set()
        self._ids = itertools.count()
        self._out: asyncio.Queue = asyncio.Queue()
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="x264")  # one thread keeps packets in order
        self.stream_config: str | None = None
        self.start = cfg.start  # where a desktop viewer begins: --start, else the first renderer's scene says
        self.projections: list = []
        self.shape: tuple[int, int] | None = None  # (height, width) of the side-by-side frame

    # -- clients ----------------------------------------------------------------------------------------
    def on_hello(self, hello: p.Hello, sole: bool = True) -> str:
        """The first hello fixes the stream's views; later clients join that stream. A hello from the only
        client watching (a desktop page entering VR, a resized window) re-shapes the stream to its views."""
        eyes = hello.eyes if self.cfg.stereo else hello.eyes[:1]
        views = []
        for e in eyes:
            w = self.cfg.eye_width
            h = int(round(w * e.viewport[3] / e.viewport[2] / 2)) * 2
            views.append(View(w, h, p.intrinsics_from_projection(e.projection, w, h)))
        if self.scheduler is None or (sole and views != self.scheduler.views):
            self._configure(views, [e.projection for e in eyes])
        self.want_key = True
        return self.stream_config

    def _configure(self, views: list[View], projections: list[np.ndarray]) -> None:
        # Frame indices go on where the old stream stopped, so the client sees one increasing sequence;
        # frames of the old shape still in flight are dropped before encoding (stream()).
        start = self.scheduler.next_index if self.scheduler else 0
        self.scheduler = Scheduler(SchedulerConfig(self.cfg.fps, self.cfg.mode,
                                                   deadline_frames=self.cfg.deadline_frames), views, next_index=start)
        for rid in self.renderers:
            self.scheduler.add_renderer(rid)
        self.reorder = ReorderBuffer(next_index=start)
        width, height = sum(v.width for v in views), max(v.height for v in views)
        self.shape = (height, width)
        self.video = H264Encoder(width, height, self.cfg.fps, self.cfg.preset, self.cfg.crf)
        self.video.encode(np.zeros((height, width, 3), np.uint8), key=True)  # learns the codec string
        self.projections = projections
        self.stream_config = p.config_message(self.video.codec_string, self.video.width, self.video.height,
                                              projections, self.start)

    def on_pose(self, pose: p.Pose, client: object = None) -> None:
        """The newest pose from any client drives the stream; a client's stale (reordered) pose does not."""
        now = time.monotonic()
        self.pose_times.append(now)
        if pose.seq > self.last_seq.get(client, -1):
            self.last_seq[client] = pose.seq
            self.pose = pose
            self.pose_arrival[(pose.seq, pose.t)] = (now, time.time(), client)
            if len(self.pose_arrival) > 1024:
                del self.pose_arrival[next(iter(self.pose_arrival))]

    # -- renderers --------------------------------------------------------------------------------------
    def learn_start(self, start: dict) -> bool:
        """A renderer's scene says where a desktop viewer begins (the encoder itself has no scene); True when
        that changes the stream's config, which clients already watching must then be sent again."""
        if self.start is not None:
            return False
        self.start = start
        if self.video is None:
            return False
        self.stream_config = p.config_message(self.video.codec_string, self.video.width, self.video.height,
                                              self.projections, start)
        self.want_key = True  # a client reconfigures its decoder on a config: it needs a key frame next
        return True

    def add_renderer(self, ws) -> str:
        rid = f"r{next(self._ids)}"
        self.renderers[rid] = ws
        if self.scheduler is not None:
            self.scheduler.add_renderer(rid)
        return rid

    def remove_renderer(self, rid: str) -> None:
        self.renderers.pop(rid, None)
        if self.scheduler is not None:
            for i in self.scheduler.remove_renderer(rid):
                self.reorder.cancel(i)

    def on_response(self, rid: str, data: bytes) -> None:
        r = p.decode_response(data)
        if self.scheduler is None:
            return
        now = time.monotonic()
        frame = self.scheduler.complete(rid, r, now)
        if frame is not None:
            self._release(self.reorder.push(frame.index, frame, now))
        elif self.scheduler.failed(r.index):
            self.reorder.cancel(r.index)

    def _release(self, frames) -> None:
        for _, frame in frames:
            self._out.put_nowait((frame, time.monotonic()))

    # -- the two loops ----------------------------------------------------------------------------------
    async def tick(self) -> None:
        """Issue frames at the target rate from the newest pose; skip overdue missing frames."""
        n = 0
        while True:
            n += 1
            await asyncio.sleep(max(0.0, self.t0 + n / self.cfg.fps - time.monotonic()))
            now = time.monotonic()
            s = self.scheduler
            if s is not None and self.pose is not None and self.clients and self.renderers:
                for rid, req in s.issue(now, self.pose.eyes, self.pose.seq, self.pose.t, now - self.t0):
                    ws = self.renderers.get(rid)
                    if ws is not None:
                        if req.eye == 0 and req.tile[1] == 0:
                            self.reorder.expect(req.index, s.deadline(req.index))
                        await ws.send_bytes(p.encode_request(req))
            self._release(self.reorder.poll(now))

    async def stream(self) -> None:
        """Encode released frames in order and send them to every client."""
        loop = asyncio.get_running_loop()
        while True:
            frame, released = await self._out.get()
            if frame.rgb.shape[:2] != self.shape:
                continue  # rendered for the stream's previous shape
            key, self.want_key = self.want_key, False
            t0 = time.perf_counter()
            rgb = draw_overlay(frame) if self.cfg.overlay else frame.rgb
            data, is_key = await loop.run_in_executor(self._pool, self.video.encode, rgb, key)
            if frame.rgb.shape[:2] != self.shape:
                self.want_key |= key  # re-shaped while this frame encoded: its packet is the old stream's
                continue
            enc_ms = (time.perf_counter() - t0) * 1e3
            now, epoch = time.monotonic(), time.time()
            arrival, arrival_epoch, owner = self.pose_arrival.get((frame.pose_seq, frame.client_ms),
                                                                  (frame.issued, epoch, None))
            packets = [p.encode_video(frame.index, is_key, frame.pose_seq, frame.client_ms, data, own)
                       for own in (False, True)]
            timing = p.timing_message(frame.index, frame.pose_seq, arrival=arrival_epoch * 1e3,
                                      queue_ms=(frame.issued - arrival) * 1e3,
                                      render_ms=(frame.completed - frame.issued) * 1e3, renderer_ms=frame.render_ms,
                                      reorder_ms=(released - frame.completed) * 1e3, encode_ms=enc_ms,
                                      sent=epoch * 1e3)
            for ws in list(self.clients):
                if not ws.closed:
                    try:
                        await ws.send_bytes(packets[ws is owner])
                        if ws in self.stats_clients:
                            await ws.send_str(timing)
                    except ConnectionError:
                        pass
            self.sent.append((now, (now - arrival) * 1e3, enc_ms, (now - released) * 1e3))

    def status(self) -> dict:
        now = time.monotonic()
        recent = [s for s in self.sent if now - s[0] < 5.0]
        span = min(5.0, now - self.t0)
        lat = sorted(s[1] for s in recent)
        s = self.scheduler
        poses = [t for t in self.pose_times if now - t < 2.0]
        last = None if self.pose is None else {"seq": self.pose.seq, "t": self.pose.t,
                                                "eye_positions": [e[:3, 3].round(5).tolist() for e in self.pose.eyes]}
        return {
            "clients": len(self.clients), "renderers": len(self.renderers),
            "pose_hz": round((len(poses) - 1) / (poses[-1] - poses[0]), 1) if len(poses) > 2 else 0.0,
            "last_pose": last,
            "delivered_fps": round(len(recent) / span, 2) if span > 0 else 0.0,
            "latency_ms_p50": round(lat[len(lat) // 2], 2) if lat else None,
            "encoder_ms_p50": round(sorted(x[2] for x in recent)[len(recent) // 2], 2) if recent else None,
            "idle_seconds": 0.0 if self.clients else round(now - self.last_client, 1),
            "frames": {"issued": s.issued if s else 0, "not_issued": s.not_issued if s else 0,
                       "released": self.reorder.stats.released, "skipped": self.reorder.stats.skipped,
                       "late": self.reorder.stats.late},
        }


SESSION = web.AppKey("session", Session)
BAD_TOKEN, SESSION_ENDED = 4401, 4410  # WebSocket close codes the client treats as final (no reconnect)


def draw_overlay(frame) -> np.ndarray:
    import cv2

    img = frame.rgb.copy()
    text = f"#{frame.index} pose {frame.pose_seq} render {frame.render_ms:.0f} ms"
    cv2.putText(img, text, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 0), 1, cv2.LINE_AA)
    return img


async def client_ws(request: web.Request) -> web.WebSocketResponse:
    session: Session = request.app[SESSION]
    ws = web.WebSocketResponse(max_msg_size=p.MAX_CLIENT_MESSAGE, heartbeat=10)
    await ws.prepare(request)
    authed = token_ok(request.query.get("token"), session.cfg.token)

    async def error(code: str, message: str) -> None:
        await ws.send_str(p.error_message(code, message))

    try:
        async for msg in ws:
            if msg.type not in (WSMsgType.TEXT, WSMsgType.BINARY):
                continue
            try:
                m = p.decode_client(msg.data)
            except p.ProtocolError as e:
                await error("bad-message", str(e))
                continue
            if isinstance(m, p.Hello):
                if not (authed or token_ok(m.token, session.cfg.token)):
                    await error("bad-token", "wrong or missing session token")
                    await ws.close(code=BAD_TOKEN, message=b"bad token")
                    break
                authed = True
                await ws.send_str(session.on_hello(m, sole=session.clients <= {ws}))
                session.clients.add(ws)
                if m.stats:
                    session.stats_clients.add(ws)
            elif not authed:
                await error("hello-first", "send hello with the session token first")
                await ws.close(code=BAD_TOKEN, message=b"hello first")
                break
            elif isinstance(m, p.Pose):
                session.on_pose(m, ws)
            elif isinstance(m, p.KeyframeRequest):
                session.want_key = True
            elif isinstance(m, p.Move):
                for r in list(session.renderers.values()):
                    await r.send_str(msg.data if isinstance(msg.data, str) else msg.data.decode())
    finally:
        session.clients.discard(ws)
        session.stats_clients.discard(ws)
        session.last_seq.pop(ws, None)
        session.last_client = time.monotonic()
    return ws


async def renderer_ws(request: web.Request) -> web.StreamResponse:
    session: Session = request.app[SESSION]
    given = request.headers.get("Authorization", "").removeprefix("Bearer ")
    if session.cfg.renderer_token and not token_ok(given, session.cfg.renderer_token):
        return web.Response(status=401, text="bad renderer token\n")
    if request.headers.get(p.START_HEADER):
        try:
            if session.learn_start(p.parse_start(request.headers[p.START_HEADER])):
                for c in list(session.clients):
                    with contextlib.suppress(ConnectionError):
                        await c.send_str(session.stream_config)
        except p.ProtocolError as e:
            print(f"encoder: a renderer's {p.START_HEADER} ignored: {e}", file=sys.stderr)
    ws = web.WebSocketResponse(max_msg_size=64 << 20, heartbeat=10)
    await ws.prepare(request)
    rid = session.add_renderer(ws)
    try:
        async for msg in ws:
            if msg.type == WSMsgType.BINARY:
                try:
                    session.on_response(rid, msg.data)
                except p.ProtocolError as e:
                    print(f"encoder: renderer {rid} sent a bad response ({e}); disconnecting it", file=sys.stderr)
                    break
    finally:
        session.remove_renderer(rid)
        await ws.close()
    return ws


async def status(request: web.Request) -> web.Response:
    return web.json_response(request.app[SESSION].status())


def make_app(cfg: SessionConfig) -> web.Application:
    app = web.Application()
    app[SESSION] = Session(cfg)
    app.add_routes([web.get("/session", client_ws), web.get("/renderers", renderer_ws), web.get("/status", status)])
    if (WEB / "index.html").is_file():
        async def index(_):
            return web.FileResponse(WEB / "index.html")

        app.add_routes([web.get("/", index), web.static("/", WEB)])

    async def loops(app):
        s = app[SESSION]
        tasks = [asyncio.create_task(s.tick()), asyncio.create_task(s.stream())]
        yield
        for t in tasks:
            t.cancel()
        s._pool.shutdown(wait=False)

    async def end(app):
        """The session is over (the encoder stops): tell clients so they stop reconnecting."""
        for ws in list(app[SESSION].clients):
            try:
                await ws.send_str(p.error_message("session-ended", "this session has ended"))
                await ws.close(code=SESSION_ENDED, message=b"session ended")
            except ConnectionError:
                pass

    app.on_shutdown.append(end)
    app.cleanup_ctx.append(loops)
    return app


async def serve(cfg: SessionConfig, host: str, port: int, stop: asyncio.Event, cert: str | None = None,
                key: str | None = None) -> web.AppRunner:
    ctx = None
    if cert:
        ctx = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
        ctx.load_cert_chain(cert, key)
    runner = web.AppRunner(make_app(cfg))
    await runner.setup()
    await web.TCPSite(runner, host, port, ssl_context=ctx).start()
    return runner


def session_url(host: str, port: int, token: str, tls: bool) -> str:
    return f"{'https' if tls else 'http'}://{host}:{port}/?token={token}"
