"""The encoder (`instantxr encoder`): one session, its clients and its renderers, over aiohttp.

    GET  /             the web client's static files (web/), when present
    GET  /session      client WebSocket (token: ?token= or the hello message), client protocol
    GET  /renderers    renderer WebSocket (Authorization: Bearer RENDERER_TOKEN), renderer protocol
    GET  /healthz      JSON, no token: alive, and how many clients and renderers (what probes and the
                       operator's idle check need, nothing about anyone's pose)
    GET  /status       JSON (Authorization: Bearer SESSION_TOKEN or RENDERER_TOKEN): the above plus
                       delivered fps, latency, frame counters, the newest pose, per-peer drops

Data flows one way: the newest pose -> Scheduler (requests to renderers) -> responses ->
ReorderBuffer (strictly increasing indices, late frames dropped) -> H.264 -> every client.
The pure parts live in scheduler.py, reorder.py and protocol.py; this file only moves bytes.

No peer can hold the session up: everything sent goes through the peer's own bounded Outbox
(outbox.py), a viewer too slow for the stream loses frames (and resumes on a key frame), a peer whose
writes stall is cut off, every peer's messages are rate-limited, and nothing waits without a deadline.
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import itertools
import os
import socket
import ssl
import sys
import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from aiohttp import WSMsgType, web

from . import depth as depth_strip
from . import protocol as p
from .outbox import Outbox
from .reorder import ReorderBuffer
from .resolution import ResolutionConfig
from .scheduler import Scheduler, SchedulerConfig, View
from .video import H264Encoder

# the web client's files: beside the package in a checkout, where INSTANTXR_WEB says in an image
WEB = Path(os.environ.get("INSTANTXR_WEB", Path(__file__).resolve().parents[1] / "web"))
BAD_TOKEN, SESSION_ENDED, SESSION_FULL = 4401, 4410, 4429  # close codes; the first two end the client's retries


@dataclass
class SessionConfig:
    token: str
    renderer_token: str  # required: without it anyone reaching the port could inject pixels
    eye_width: int = 640  # pixels per eye; the height follows the client's viewport aspect (at most 2x)
    fps: float = 30.0
    mode: str = "frames"  # "frames" or "tiles"
    deadline_frames: float = 6.0
    preset: str = "ultrafast"
    crf: int = 23
    stereo: bool = True
    overlay: bool = False  # debug: frame index, pose sequence and render ms drawn into each frame
    start: dict | None = None  # where a desktop viewer starts: {"position": [3], "yaw": rad, "pitch": rad}
    max_viewers: int = 16
    max_waiting: int = 64  # sockets open that have not said hello yet
    hello_timeout: float = 10.0  # seconds a new socket has to say hello
    message_hz: float = 250.0  # a viewer's messages decoded per second at most (the web client sends 100)
    queued_frames: int = 6  # video packets waiting for one viewer before its frames are dropped (~0.2 s)
    send_timeout: float = 10.0  # one write stuck this long: the peer's transport is dead, abort it
    first_frame_s: float = 20.0  # how long a frame may take before any has come back (a cold renderer)
    renderers_expected: int = 0  # how many renderers the session is meant to have, for the page (0: not known)
    renderers_expected_file: str | None = None  # ...or a file saying so, re-read (a mounted ConfigMap under k8s)
    expected_poll_s: float = 2.0  # how often that file is read
    depth: bool = True  # frames carry depth (encoder/depth.py) when the viewer shaping the stream asks for it
    reuse: bool = True  # renderers may reuse their last frame's pixels (renderer/reuse.py)
    foveation: str = "off"  # encoder/resolution.py's LEVELS
    dynamic_resolution: bool = False  # hold the frame rate by the surround's stride


def token_ok(given: str | None, expected: str) -> bool:
    return bool(expected) and given is not None and hmac.compare_digest(given.encode(), expected.encode())


class TokenBucket:
    """`rate` per second, bursts of `burst`; the caller passes the clock."""

    def __init__(self, rate: float, burst: float):
        self.rate, self.burst, self.tokens, self.t = rate, burst, burst, None

    def take(self, now: float) -> bool:
        if self.t is not None:
            self.tokens = min(self.burst, self.tokens + (now - self.t) * self.rate)
        self.t = now
        if self.tokens >= 1:
            self.tokens -= 1
            return True
        return False


class Viewer:
    """One client socket as the session sees it."""

    def __init__(self, ws, outbox: Outbox, cfg: SessionConfig):
        self.ws, self.outbox = ws, outbox
        self.stats = False
        self.needs_key = False  # one of its packets was dropped: deltas are useless to it until a key frame
        self.key_asked = -1e9  # when it last caused a key frame (at most one a second per viewer)
        self.key_pending = False  # it asked for one inside that second: granted once the second is over
        self.dropped = 0
        self.bucket = TokenBucket(cfg.message_hz, cfg.message_hz / 4)
        self.decoded = 0  # messages decoded (what the rate limit let through)
        self.pending: str | bytes | None = None  # its newest message over the rate limit, handled later
        self.renderers_told: str | None = None  # the renderers message it has; a newer one waits for room


class Session:
    def __init__(self, cfg: SessionConfig, clock=time.monotonic):
        self.cfg, self.clock = cfg, clock
        self.viewers: dict[object, Viewer] = {}  # socket -> viewer (said hello with the right token)
        self.viewers_joined = 0  # ever: `up` tells joins from it, however brief
        self.waiting = 0  # sockets not yet past hello
        self.renderers: dict[str, Outbox] = {}
        self.expected = cfg.renderers_expected
        self._expected_error: str | None = None  # the last complaint about the count's file, said once
        self.renderers_text = p.renderers_message(0, self.expected)  # made once per join or leave
        self.scheduler: Scheduler | None = None
        self.reorder = ReorderBuffer()
        self.video = None
        self.pose: p.Pose | None = None
        self.want_key = True
        self.t0 = clock()
        self.last_client = clock()
        # (time sent, ms pose arrival to sent, x264 ms, ms release to sent, rays, render work ms): 5 s at the
        # highest fps a session may ask (120) and more, so the delivered fps is never capped by the window
        self.sent: deque = deque(maxlen=1024)
        self.pose_arrival: dict[tuple, tuple] = {}  # (seq, client ms) -> (monotonic, epoch, client) arrival
        self.last_seq: dict[object, int] = {}  # client -> its newest pose sequence (sequences are per client)
        self.pose_times: deque = deque(maxlen=256)  # monotonic arrival of recent poses (the pose rate)
        self.poses_received = 0
        self._ids = itertools.count()
        self._out: deque = deque()  # released frames waiting for the encoder thread (newest 2 kept)
        self._out_ready = asyncio.Event()
        self.overrun = 0  # released frames the encoder never got to (it was slower than the renderers)
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="x264")  # one thread keeps packets in order
        self.stream_config: str | None = None
        self.start = cfg.start  # where a desktop viewer begins: --start, else the first renderer's scene says
        self.projections: list = []
        self.shape: tuple[int, int] | None = None  # (height, width) of the side-by-side frame
        self.depth: dict | None = None  # the depth strip's layout when the stream carries depth

    # -- clients ----------------------------------------------------------------------------------------
    def eye_size(self, e: p.Eye) -> tuple[int, int]:
        """The stream's size for one eye: the session's width (made even), the viewport's aspect, the height
        (even) at most twice the width, so one viewer's odd window cannot make every frame cost many times more."""
        w = self.cfg.eye_width + self.cfg.eye_width % 2  # even: the page splits the coded width evenly
        h = int(round(w * e.viewport[3] / e.viewport[2] / 2)) * 2
        return w, min(max(h, 16), 2 * w)

    def on_hello(self, hello: p.Hello, sole: bool = True) -> str:
        """The first hello fixes the stream's views; later clients join that stream. A hello from the only
        client watching (a desktop page entering VR, a resized window) re-shapes the stream to its views."""
        eyes = hello.eyes if self.cfg.stereo else hello.eyes[:1]
        views = []
        for e in eyes:
            w, h = self.eye_size(e)
            views.append(View(w, h, p.intrinsics_from_projection(e.projection, w, h)))
        depth = self.cfg.depth and hello.depth
        if self.scheduler is None or (sole and (views != self.scheduler.views or depth != bool(self.depth))):
            self._configure(views, [e.projection for e in eyes], depth)
        self.want_key = True
        return self.stream_config

    def _configure(self, views: list[View], projections: list[np.ndarray], depth: bool = False) -> None:
        # Frame indices go on where the old stream stopped, so the client sees one increasing sequence;
        # frames of the old shape still in flight are dropped before encoding (stream()).
        old = self.scheduler
        start = old.next_index if old else 0
        cfg = SchedulerConfig(self.cfg.fps, self.cfg.mode, deadline_frames=self.cfg.deadline_frames,
                              first_frame_s=self.cfg.first_frame_s, reuse=self.cfg.reuse,
                              resolution=ResolutionConfig(self.cfg.foveation, self.cfg.dynamic_resolution))
        self.scheduler = Scheduler(cfg, views, next_index=start)
        if old is not None:
            self.scheduler.carry_over(old)
        for rid in self.renderers:
            self.scheduler.add_renderer(rid)
        self.reorder = ReorderBuffer(next_index=start)
        width, height = sum(v.width for v in views), max(v.height for v in views)
        self.shape = (height, width)
        self.depth = depth_strip.describe(height, views[0].width) if depth else None
        coded = height + (self.depth["rows"] if self.depth else 0)
        self.video = H264Encoder(width, coded, self.cfg.fps, self.cfg.preset, self.cfg.crf)
        if old is None:  # said once: which encoder runs matters (NVENC replaces libx264 when it opens)
            print(f"encoder: H.264 by {self.video.name}", file=sys.stderr, flush=True)
        self.video.encode(np.zeros((coded, width, 3), np.uint8), key=True)  # learns the codec string
        self.projections = projections
        self.stream_config = self._config_text()

    def _config_text(self) -> str:
        return p.config_message(self.video.codec_string, self.video.width, self.video.height, self.projections,
                                self.start, self.depth)

    def picture(self, frame) -> np.ndarray:
        """What is encoded for a frame: its colour (with the debug overlay), and its depth strip under it."""
        rgb = draw_overlay(frame) if self.cfg.overlay else frame.rgb
        if not self.depth:
            return rgb
        views = self.scheduler.views
        return np.concatenate([rgb, depth_strip.strip(frame.depth, views[0].width, len(views))])

    def on_pose(self, pose: p.Pose, client: object = None) -> None:
        """The newest pose from any client drives the stream; a client's stale (reordered) pose does not."""
        now = self.clock()
        self.pose_times.append(now)
        self.poses_received += 1
        if pose.seq > self.last_seq.get(client, -1):
            self.last_seq[client] = pose.seq
            self.pose = pose
            self.pose_arrival[(pose.seq, pose.t)] = (now, time.time(), client)
            if len(self.pose_arrival) > 1024:
                del self.pose_arrival[next(iter(self.pose_arrival))]

    def join(self, ws, outbox: Outbox, hello: p.Hello) -> Viewer | None:
        """An authenticated hello: the socket becomes a viewer (None when the session is full)."""
        v = self.viewers.get(ws)
        if v is None:
            if len(self.viewers) >= self.cfg.max_viewers:
                return None
            v = self.viewers[ws] = Viewer(ws, outbox, self.cfg)
            self.viewers_joined += 1
        v.stats = hello.stats
        self.send_control(v, self.on_hello(hello, sole=set(self.viewers) <= {ws}))
        v.renderers_told = None
        self.tell_renderers(v)
        return v

    def tell_renderers(self, v: Viewer) -> None:
        """How many renderers have joined, when it changed. Unlike a config it may wait, and it never takes a
        viewer's last free slot from a video packet: a viewer with no room for it now gets the newest count
        after its next packet or pose (a renderer joining and leaving in a loop cuts no slow viewer off)."""
        text = self.renderers_text
        if text != v.renderers_told and v.outbox.room >= 2 and v.outbox.offer(text):
            v.renderers_told = text

    def announce_renderers(self) -> None:
        self.renderers_text = p.renderers_message(len(self.renderers), self.expected)
        for v in list(self.viewers.values()):
            self.tell_renderers(v)

    def read_expected(self) -> None:
        """The renderer count from --renderers-expected-file, when it changed: a number 0..1024, or the last
        good one stays with a one-line log (kubelet swaps a mounted ConfigMap's files in one rename)."""
        path = self.cfg.renderers_expected_file
        try:
            if not Path(path).is_file():  # a FIFO would block the loop, a device never end
                raise ValueError("not a regular file")
            with open(path, "rb") as f:
                text = f.read(33)
            if len(text) > 32:
                raise ValueError("longer than a count")
            n = int(text.decode("ascii").strip())
            if not 0 <= n <= 1024:
                raise ValueError(f"{n} is outside 0..1024")
        except (OSError, UnicodeDecodeError, ValueError) as e:
            if self._expected_error != str(e):
                self._expected_error = str(e)
                print(f"encoder: {path}: {e.__class__.__name__}: {e}; the renderer count stays {self.expected}",
                      file=sys.stderr, flush=True)
            return
        self._expected_error = None
        if n != self.expected:
            self.expected = n
            self.announce_renderers()

    async def watch_expected(self) -> None:
        while True:
            self.read_expected()
            await asyncio.sleep(self.cfg.expected_poll_s)

    def leave(self, ws) -> None:
        self.viewers.pop(ws, None)
        self.last_seq.pop(ws, None)
        self.last_client = self.clock()

    def receive(self, v: Viewer, data: str | bytes) -> None:
        """A viewer's message. Past its rate limit it is not even decoded: only the newest such message
        is kept (a pose flood then costs one decode per tick, and the newest pose still wins)."""
        if not v.bucket.take(self.clock()):
            v.pending = data
            return
        v.decoded += 1
        try:
            m = p.decode_client(data)
        except p.ProtocolError as e:
            self.send_control(v, p.error_message("bad-message", str(e)))
            return
        if isinstance(m, p.Pose):
            self.on_pose(m, v.ws)
            self.tell_renderers(v)  # no frames flow while no renderer has joined: the count still gets there
        elif isinstance(m, p.Hello):  # the socket is authenticated already: a re-shape (entering VR)
            self.join(v.ws, v.outbox, m)
        elif isinstance(m, p.KeyframeRequest):
            self._ask_key(v)
        elif isinstance(m, p.Move):
            text = data if isinstance(data, str) else data.decode()
            for box in self.renderers.values():
                self._to_renderer(box, text)

    def _flush_pending(self) -> None:
        for v in list(self.viewers.values()):
            if v.pending is not None:
                data, v.pending = v.pending, None
                self.receive(v, data)  # kept pending again if the budget is still spent

    def _ask_key(self, v: Viewer) -> None:
        """A viewer needs a key frame. At most one a second per viewer (one that keeps losing packets cannot
        turn the stream into key frames); a request inside that second is kept for when it is over, never
        dropped: the viewer shows nothing until its key frame comes."""
        v.key_pending = True
        self.grant_keys()

    def grant_keys(self) -> None:
        """Key frames whose viewer's second is over (on each request, and before each frame is encoded)."""
        now = self.clock()
        for v in self.viewers.values():
            if v.key_pending and now - v.key_asked >= 1.0:
                v.key_pending, v.key_asked = False, now
                self.want_key = True

    def send_control(self, v: Viewer, text: str) -> None:
        """Config and error messages must arrive: a viewer too far behind to take one is cut off."""
        if not v.outbox.offer(text):
            v.outbox.kill()

    def _deliver(self, v: Viewer, packet: bytes, key: bool, timing: str) -> None:
        self._deliver_video(v, packet, key, timing)
        self.tell_renderers(v)

    def _deliver_video(self, v: Viewer, packet: bytes, key: bool, timing: str) -> None:
        if v.needs_key and not key:
            v.dropped += 1
            return
        if v.outbox.offer(packet):
            v.needs_key = False
            if v.stats:
                v.outbox.offer(timing)
        else:  # too slow for the stream: drop, and resume on a key frame once it has caught up
            v.dropped += 1
            v.needs_key = True

    # -- renderers --------------------------------------------------------------------------------------
    def learn_start(self, start: dict) -> None:
        """A renderer's scene says where a desktop viewer begins (the encoder itself has no scene); the first
        one to say so changes the stream's config, which clients already watching are then sent again."""
        if self.start is not None:
            return
        self.start = start
        if self.video is None:
            return
        self.stream_config = self._config_text()
        self.want_key = True  # a client reconfigures its decoder on a config: it needs a key frame next
        for v in list(self.viewers.values()):
            self.send_control(v, self.stream_config)

    def add_renderer(self, outbox: Outbox) -> str:
        rid = f"r{next(self._ids)}"
        self.renderers[rid] = outbox
        if self.scheduler is not None:
            self.scheduler.add_renderer(rid)
        self.announce_renderers()
        return rid

    def remove_renderer(self, rid: str) -> None:
        self.renderers.pop(rid, None)
        if self.scheduler is not None:
            for i in self.scheduler.remove_renderer(rid):
                self.reorder.cancel(i)
        self.announce_renderers()

    def on_response(self, rid: str, data: bytes) -> None:
        r = p.decode_response(data)
        if self.scheduler is None:
            return
        now = self.clock()
        frame = self.scheduler.complete(rid, r, now)
        if frame is not None:
            self._release(self.reorder.push(frame.index, frame, now))
        elif self.scheduler.failed(r.index):
            self.reorder.cancel(r.index)

    @staticmethod
    def _to_renderer(box: Outbox, msg: bytes | str) -> None:
        if not box.offer(msg):
            box.kill()  # a renderer that does not read its requests is as good as gone

    def _release(self, frames) -> None:
        for _, frame in frames:
            self._out.append((frame, self.clock()))
            if len(self._out) > 2:  # the encoder is behind: the oldest frame is the one not worth showing
                self._out.popleft()
                self.overrun += 1
            self._out_ready.set()

    # -- the two loops ----------------------------------------------------------------------------------
    def step(self, now: float) -> None:
        """One tick: the newest pose becomes a frame's requests; overdue work is taken back or given up."""
        self._flush_pending()
        s = self.scheduler
        if s is None:
            return
        reissued, lost = s.expire(now)
        for i in lost:
            self.reorder.cancel(i)
        requests = list(reissued)
        if self.pose is not None and self.viewers and self.renderers:
            for rid, req in s.issue(now, self.pose.eyes, self.pose.seq, self.pose.t, now - self.t0):
                if req.eye == 0 and req.tile[1] == 0:
                    self.reorder.expect(req.index, s.deadline(req.index))
                requests.append((rid, req))
        for rid, req in requests:
            box = self.renderers.get(rid)
            if box is not None:
                self._to_renderer(box, p.encode_request(req))
        self._release(self.reorder.poll(now))

    async def tick(self) -> None:
        n = 0
        while True:
            n += 1
            await asyncio.sleep(max(0.0, self.t0 + n / self.cfg.fps - self.clock()))
            self.step(self.clock())

    async def stream(self) -> None:
        """Encode released frames in order and offer them to every viewer."""
        loop = asyncio.get_running_loop()
        while True:
            while not self._out:
                self._out_ready.clear()
                await self._out_ready.wait()
            frame, released = self._out.popleft()
            if frame.rgb.shape[:2] != self.shape:
                continue  # rendered for the stream's previous shape
            for v in self.viewers.values():  # a viewer that dropped packets and has caught up
                if v.needs_key and v.outbox.empty:
                    v.key_pending = True
            self.grant_keys()
            key, self.want_key = self.want_key, False
            t0 = time.perf_counter()
            # The picture is made here, not in the encoder's thread: a hello may re-shape the stream meanwhile
            # (a page entering VR), and the frame must be laid out by the views it was rendered for.
            video = self.video
            data, is_key = await loop.run_in_executor(self._pool, video.encode, self.picture(frame), key)
            if video is not self.video:  # re-shaped while this frame encoded (a new size, or depth on or off)
                self.want_key |= key  # its packet is the old stream's
                continue
            enc_ms = (time.perf_counter() - t0) * 1e3
            now, epoch = self.clock(), time.time()
            arrival, arrival_epoch, owner = self.pose_arrival.get((frame.pose_seq, frame.client_ms),
                                                                  (frame.issued, epoch, None))
            packets = [p.encode_video(frame.index, is_key, frame.pose_seq, frame.client_ms, data, own)
                       for own in (False, True)]
            timing = p.timing_message(frame.index, frame.pose_seq, arrival=arrival_epoch * 1e3,
                                      queue_ms=(frame.issued - arrival) * 1e3,
                                      render_ms=(frame.completed - frame.issued) * 1e3, renderer_ms=frame.render_ms,
                                      reorder_ms=(released - frame.completed) * 1e3, encode_ms=enc_ms,
                                      sent=epoch * 1e3, rays=frame.rays, stride=frame.stride)
            for ws, v in list(self.viewers.items()):
                self._deliver(v, packets[ws is owner], is_key, timing)
            self.sent.append((now, (now - arrival) * 1e3, enc_ms, (now - released) * 1e3, frame.rays, frame.work_ms))

    def health(self) -> dict:
        """Counts and rates only (no token needed): what probes, the idle check and the operator's autoscaler
        read. frame_work_ms is the median render time per frame, summed over its parts, of the last 5 s."""
        now = self.clock()
        recent = [s for s in self.sent if now - s[0] < 5.0]
        span = min(5.0, now - self.t0)
        work = sorted(s[5] for s in recent)
        return {"ok": True, "clients": len(self.viewers), "renderers": len(self.renderers),
                "idle_seconds": 0.0 if self.viewers else round(now - self.last_client, 1),
                "delivered_fps": round(len(recent) / span, 2) if span > 0 else 0.0,
                "frame_work_ms": round(work[len(work) // 2], 1) if work else 0.0}

    def status(self) -> dict:
        now = self.clock()
        recent = [s for s in self.sent if now - s[0] < 5.0]
        lat = sorted(s[1] for s in recent)
        s = self.scheduler
        poses = [t for t in self.pose_times if now - t < 2.0]
        last = None if self.pose is None else {"seq": self.pose.seq, "t": self.pose.t,
                                                "eye_positions": [e[:3, 3].round(5).tolist() for e in self.pose.eyes]}
        return {
            **self.health(),
            "viewers_joined": self.viewers_joined,
            "poses_received": self.poses_received,
            "pose_hz": round((len(poses) - 1) / (poses[-1] - poses[0]), 1) if len(poses) > 2 else 0.0,
            "last_pose": last,
            "latency_ms_p50": round(lat[len(lat) // 2], 2) if lat else None,
            "encoder_ms_p50": round(sorted(x[2] for x in recent)[len(recent) // 2], 2) if recent else None,
            "frames": {"issued": s.issued if s else 0, "not_issued": s.not_issued if s else 0,
                       "released": self.reorder.stats.released, "skipped": self.reorder.stats.skipped,
                       "late": self.reorder.stats.late, "expired": s.expired if s else 0,
                       "reissued": s.reissued if s else 0, "encoder_overrun": self.overrun},
            "viewers_dropped": sorted(v.dropped for v in self.viewers.values()),
            "renderers_stalled": sum(bool(s and s.stalled(r)) for r in self.renderers),
            # rendering less: rays the renderers rendered per frame (reuse, foveation) and the surround's stride
            "rays_per_frame": round(sum(x[4] for x in recent) / len(recent)) if recent else None,
            "stride": round(s.resolution.stride, 3) if s else None,
        }


SESSION = web.AppKey("session", Session)


def draw_overlay(frame) -> np.ndarray:
    import cv2

    img = frame.rgb.copy()
    text = f"#{frame.index} pose {frame.pose_seq} render {frame.render_ms:.0f} ms"
    cv2.putText(img, text, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 0), 1, cv2.LINE_AA)
    return img


def _bearer(request: web.Request) -> str:
    return request.headers.get("Authorization", "").removeprefix("Bearer ")


def _outbox(request: web.Request, ws: web.WebSocketResponse, cfg: SessionConfig, **limits) -> Outbox:
    transport = request.transport

    async def send(msg):
        await (ws.send_str(msg) if isinstance(msg, str) else ws.send_bytes(msg))

    return Outbox(send, lambda: transport is not None and transport.abort(), send_timeout=cfg.send_timeout,
                  **limits).start()


async def _refuse(ws: web.WebSocketResponse, code: str, message: str, close_code: int) -> None:
    with contextlib.suppress(ConnectionError, TimeoutError, RuntimeError):
        await asyncio.wait_for(ws.send_str(p.error_message(code, message)), 2.0)
        await asyncio.wait_for(ws.close(code=close_code, message=code.encode()), 2.0)


async def _hello(ws: web.WebSocketResponse, session: Session, query_token: str | None):
    """Wait (bounded) for the socket's hello. Returns it, or None once the socket has been refused."""
    cfg = session.cfg
    loop = asyncio.get_running_loop()
    end = loop.time() + cfg.hello_timeout
    for _ in range(8):  # a few malformed messages are answered, then the socket must get it right
        try:
            msg = await ws.receive(timeout=max(0.0, end - loop.time()))
        except TimeoutError:
            await _refuse(ws, "hello-first", f"no hello within {cfg.hello_timeout:g} s", BAD_TOKEN)
            return None
        if msg.type not in (WSMsgType.TEXT, WSMsgType.BINARY):
            return None
        try:
            m = p.decode_client(msg.data)
        except p.ProtocolError as e:
            with contextlib.suppress(ConnectionError, TimeoutError, RuntimeError):
                await asyncio.wait_for(ws.send_str(p.error_message("bad-message", str(e))), 2.0)
            continue
        if not isinstance(m, p.Hello):
            await _refuse(ws, "hello-first", "send hello with the session token first", BAD_TOKEN)
            return None
        if not (token_ok(query_token, cfg.token) or token_ok(m.token, cfg.token)):
            await _refuse(ws, "bad-token", "wrong or missing session token", BAD_TOKEN)
            return None
        return m
    await _refuse(ws, "hello-first", "send hello with the session token first", BAD_TOKEN)
    return None


async def client_ws(request: web.Request) -> web.StreamResponse:
    session: Session = request.app[SESSION]
    if session.waiting >= session.cfg.max_waiting:
        return web.Response(status=503, text="too many sockets waiting to say hello\n")
    ws = web.WebSocketResponse(max_msg_size=p.MAX_CLIENT_MESSAGE, heartbeat=10)
    await ws.prepare(request)
    session.waiting += 1
    try:
        hello = await _hello(ws, session, request.query.get("token"))
    finally:
        session.waiting -= 1
    if hello is None:
        return ws
    box = _outbox(request, ws, session.cfg, max_messages=2 * session.cfg.queued_frames + 4)
    try:
        if session.join(ws, box, hello) is None:
            await _refuse(ws, "session-full", f"this session has {session.cfg.max_viewers} viewers", SESSION_FULL)
            return ws
        async for msg in ws:
            v = session.viewers.get(ws)
            if v is None or box.dead:
                break
            if msg.type in (WSMsgType.TEXT, WSMsgType.BINARY):
                session.receive(v, msg.data)
    finally:
        session.leave(ws)
        await box.close()
    return ws


async def renderer_ws(request: web.Request) -> web.StreamResponse:
    session: Session = request.app[SESSION]
    if not token_ok(_bearer(request), session.cfg.renderer_token):
        return web.Response(status=401, text="bad renderer token\n")
    if request.headers.get(p.START_HEADER):
        try:
            session.learn_start(p.parse_start(request.headers[p.START_HEADER]))
        except p.ProtocolError as e:
            print(f"encoder: a renderer's {p.START_HEADER} ignored: {e}", file=sys.stderr)
    ws = web.WebSocketResponse(max_msg_size=p.response_limit(2 * session.cfg.eye_width ** 2), heartbeat=10)
    await ws.prepare(request)
    # requests are ~330 bytes and a renderer holds a handful: a backlog of 64 means it stopped reading
    box = _outbox(request, ws, session.cfg, max_messages=64)
    rid = session.add_renderer(box)
    try:
        async for msg in ws:
            if box.dead:
                break
            if msg.type == WSMsgType.BINARY:
                try:
                    session.on_response(rid, msg.data)
                except p.ProtocolError as e:
                    print(f"encoder: renderer {rid} sent a bad response ({e}); disconnecting it", file=sys.stderr)
                    break
    finally:
        session.remove_renderer(rid)
        await box.close()
        with contextlib.suppress(ConnectionError, TimeoutError, RuntimeError):
            await asyncio.wait_for(ws.close(), 2.0)
    return ws


async def healthz(request: web.Request) -> web.Response:
    return web.json_response(request.app[SESSION].health())


async def status(request: web.Request) -> web.Response:
    session: Session = request.app[SESSION]
    given = _bearer(request)
    if not (token_ok(given, session.cfg.token) or token_ok(given, session.cfg.renderer_token)):
        return web.Response(status=401, text="/status needs Authorization: Bearer TOKEN (/healthz does not)\n")
    return web.json_response(session.status())


def _fatal(task: asyncio.Task) -> None:
    """A session loop that died would leave the encoder up and streaming nothing: say why and exit, so that
    whatever runs it (up, a Deployment) starts it again."""
    if not task.cancelled() and task.exception() is not None:
        e = task.exception()
        print(f"encoder: the session's {task.get_coro().__name__} loop failed: {e!r}; exiting", file=sys.stderr,
              flush=True)
        os._exit(70)


def make_app(cfg: SessionConfig) -> web.Application:
    app = web.Application()
    app[SESSION] = Session(cfg)
    app.add_routes([web.get("/session", client_ws), web.get("/renderers", renderer_ws), web.get("/status", status),
                    web.get("/healthz", healthz)])
    if (WEB / "index.html").is_file():
        async def index(_):
            return web.FileResponse(WEB / "index.html")

        app.add_routes([web.get("/", index), web.static("/", WEB)])

    async def loops(app):
        s = app[SESSION]
        tasks = [asyncio.create_task(s.tick()), asyncio.create_task(s.stream())]
        if s.cfg.renderers_expected_file:
            tasks.append(asyncio.create_task(s.watch_expected()))
        for t in tasks:
            t.add_done_callback(_fatal)
        yield
        for t in tasks:
            t.cancel()
        s._pool.shutdown(wait=False)

    async def end(app):
        """The session is over (the encoder stops): tell clients so they stop reconnecting."""
        viewers = list(app[SESSION].viewers)
        await asyncio.gather(*(_refuse(ws, "session-ended", "this session has ended", SESSION_ENDED)
                               for ws in viewers))

    app.on_shutdown.append(end)
    app.cleanup_ctx.append(loops)
    return app


async def serve(cfg: SessionConfig, host: str, port: int, stop: asyncio.Event, cert: str | None = None,
                key: str | None = None, local: socket.socket | None = None) -> web.AppRunner:
    """Serve the session on host:port (TLS with cert and key) and, given `local` (a socket bound to a loopback
    port), in plain HTTP there too: renderers on this machine join there (`up --lan`), with no certificate to
    trust. The socket comes bound from `up`, so no other process can take its port in between."""
    ctx = None
    if cert:
        ctx = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
        ctx.load_cert_chain(cert, key)
    runner = web.AppRunner(make_app(cfg))
    await runner.setup()
    await web.TCPSite(runner, host, port, ssl_context=ctx).start()
    if local is not None:
        await web.SockSite(runner, local).start()
    return runner


def session_url(host: str, port: int, tls: bool) -> str:
    """The page's address without its token (which never goes to a log)."""
    return f"{'https' if tls else 'http'}://{host}:{port}/"
