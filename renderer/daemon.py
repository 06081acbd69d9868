"""The renderer daemon (`instantxr renderer`): dials the encoder and renders the frames it asks for.

Renderers connect to the encoder (ws://ENCODER/renderers), so they can join or leave at any
time: a new pod is used as soon as it connects, a dead one costs only its own requests.
Requests (encoder/protocol.py) arrive pipelined; one render thread owns the GL context and
the model and takes them in order, dropping any that can no longer start within its
budget. Each answer carries the tile's RGB8, depth in metres, timings and the rays it rendered: a request
may let the renderer reuse its last frame and ask for a foveated frame (renderer/planner.py), so a frame
costs only what it newly needs. A malformed request is answered with an error and the connection goes on.

Beside that, an HTTP port serves /healthz (200 once the scene is loaded: readiness) and
/metrics (Prometheus text: requests, drops, errors, render milliseconds).

A pooled renderer (`--pool`: a Scene's warm renderers) loads its scene and waits, joined to nobody, until the
operator hands it to a session: POST /assign with the pool's token, naming the session's encoder and
renderer token. It is assigned once; it never goes back to the pool (the operator replaces it there).
"""

from __future__ import annotations

import asyncio
import hmac
import json
import queue
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from aiohttp import ClientSession, WSMsgType, web

from instantxr.encoder import protocol as p


@dataclass
class Metrics:
    requests: int = 0
    rendered: int = 0
    dropped: int = 0
    errors: int = 0
    render_ms_sum: float = 0.0
    connected: bool = False

    def text(self) -> str:
        rows = [("requests_total", self.requests), ("rendered_total", self.rendered),
                ("dropped_total", self.dropped), ("errors_total", self.errors),
                ("render_ms_sum", round(self.render_ms_sum, 3)), ("connected", int(self.connected))]
        return "".join(f"instantxr_renderer_{k} {v}\n" for k, v in rows)


def scene_pose(c2w_xr: np.ndarray, scene_from_xr: np.ndarray) -> np.ndarray:
    """An XR camera-to-world pose in scene units: position through the similarity, rotation kept orthonormal."""
    s = np.cbrt(np.linalg.det(scene_from_xr[:3, :3]))
    out = np.eye(4)
    out[:3, :3] = scene_from_xr[:3, :3] / s @ c2w_xr[:3, :3]
    out[:3, 3] = scene_from_xr[:3, :3] @ c2w_xr[:3, 3] + scene_from_xr[:3, 3]
    return out


def start_view(scene: Path, field=None) -> dict:
    """Where a viewer starts, as the config message's {"position", "yaw", "pitch"} in XR metres (the web
    client's conventions: yaw about +y from -z, pitch up): a training camera's pose on the desktop, and in VR
    the floor under it, facing its way. With the trained field, the first training camera
    under which a person fits (not one held over the table); without it, or where none is clear, the first."""
    from .artifact import read_manifest, read_transforms
    from .surfaces import clear_to_stand

    m = read_manifest(scene)
    xr_from_scene = np.linalg.inv(m.scene_from_xr)
    poses = read_transforms(scene / "transforms.json")
    cams = [scene_pose(f.c2w, xr_from_scene) for f in poses.split("train") or poses.frames]
    c2w = cams[0]
    if field is not None:
        c2w = next((c for c in cams if clear_to_stand(field, m, c[:3, 3])), cams[0])
    fwd = -c2w[:3, 2]
    return {"position": c2w[:3, 3].round(4).tolist(), "yaw": float(np.arctan2(-fwd[0], -fwd[2])),
            "pitch": float(np.arcsin(np.clip(fwd[1], -1, 1)))}


class SceneBackend:
    """Renders with the trained scene and its assets (HybridScene)."""

    REFRESH_S = 1.0  # how often a frame looks whether scene.json or the asset list was rewritten

    def __init__(self, scene: Path, device: str = "cpu", clock=time.monotonic, reuse: bool | None = None,
                 reuse_config=None):
        self.scene, self.device, self.clock = scene, device, clock
        self.reuse_config = reuse_config  # a reuse.ReuseConfig in metres (None: the defaults)
        # Reuse's reprojection runs on the CPU: on a GPU renderer it would cost more than it saves (unmeasured),
        # so there it is off unless asked for.
        self.reuse = device == "cpu" if reuse is None else reuse
        self.planner = self.fresh = None  # made on load: the reusing one in the scene's units, and one that is not
        self.hybrid = None
        self.start = None  # told to the encoder on joining (the encoder has no scene); known once loaded
        self.looked = 0.0

    def load(self) -> None:
        from .compose import HybridScene

        self.hybrid = HybridScene(self.scene, self.device)
        h = self.hybrid
        self.start = start_view(self.scene, h.field)
        from .planner import Planner
        from .reuse import ReuseConfig

        self.fresh = Planner(None)
        cfg = (self.reuse_config or ReuseConfig()).in_scene_units(h.manifest.metres_to_scene)
        self.planner = Planner(cfg, clock=self.clock) if self.reuse else self.fresh

    def render(self, r: p.FrameRequest) -> tuple[bytes, bytes, float, float, int]:
        """RGB8, float16 metres (inf: nothing), GL ms, NeRF ms and the rays rendered: only those the last
        frame cannot supply (when the request allows reuse) of the foveation's inset and lattice."""
        import torch

        from .camera import Intrinsics, Tile
        from .foveation import Fovea

        h = self.hybrid
        if self.clock() - self.looked >= self.REFRESH_S:
            self.looked = self.clock()
            h.refresh()  # a new alignment moves the eye, not the scene: the histories (in scene units) hold
        k = Intrinsics(*r.intrinsics, r.width, r.height)
        tile = Tile(*r.tile)
        c2w = scene_pose(r.c2w, h.manifest.scene_from_xr)
        t0 = time.perf_counter()
        layer = h.draw_assets(k, c2w, r.scene_time, tile)
        t1 = time.perf_counter()
        covered = None if layer is None else torch.from_numpy(np.ascontiguousarray(layer.alpha > 0))
        planner = self.planner if r.flags & p.REUSE else self.fresh
        out = planner.frame((r.eye, r.tile), k, tile, c2w, Fovea(*r.fovea),
                            lambda idx: h.composite(k, c2w, layer, tile, idx), covered)
        rgb = (out.rgb.numpy() * 255 + 0.5).astype(np.uint8)
        depth = out.depth.numpy() / h.manifest.metres_to_scene
        depth = np.where(out.opacity.numpy() > 0.5, depth, np.inf).astype(np.float16)
        return rgb.tobytes(), depth.tobytes(), (t1 - t0) * 1e3, (time.perf_counter() - t1) * 1e3, out.rays

    def move(self, m: p.Move) -> None:
        if m.asset in self.hybrid.assets:
            self.hybrid.move(m.asset, m.translation, m.rotation, m.scale)


class PatternBackend:
    """A synthetic renderer for tests and benchmarks: renderer/pattern.py's world, after a render time drawn
    from a lognormal distribution (per whole eye; a tile takes its share)."""

    def __init__(self, median_ms: float = 20.0, sigma: float = 0.0, seed: int = 0):
        self.median_ms, self.sigma = median_ms, sigma
        self.rng = np.random.default_rng(seed)

    def load(self) -> None:
        pass

    def render(self, r: p.FrameRequest) -> tuple[bytes, bytes, float, float, int]:
        from . import pattern
        from .camera import Intrinsics, Tile

        t0 = time.perf_counter()
        x, y, w, h = r.tile
        img, depth = pattern.render(Intrinsics(*r.intrinsics, r.width, r.height), r.c2w, Tile(*r.tile), r.eye)
        # median_ms is a whole eye's render time; a tile costs its share of the pixels, as a NeRF's would
        share = w * h / (r.width * r.height)
        jitter = float(self.rng.lognormal(0.0, self.sigma)) if self.sigma else 1.0
        wait = self.median_ms * share * jitter / 1e3
        time.sleep(max(0.0, wait - (time.perf_counter() - t0)))
        return img.tobytes(), depth.astype(np.float16).tobytes(), 0.0, (time.perf_counter() - t0) * 1e3, w * h

    def move(self, m) -> None:
        pass


@dataclass
class Daemon:
    backend: object
    encoder_url: str  # "" while a pooled renderer waits for its session
    token: str = ""
    metrics: Metrics = field(default_factory=Metrics)
    ready: bool = False
    pool_token: str = ""  # a pooled renderer: the token POST /assign must carry
    assigned: asyncio.Event = field(default_factory=asyncio.Event)
    # where a pooled renderer keeps its assignment (the pod's own emptyDir), so that a restarted container
    # rejoins its session instead of waiting, Ready, for an assignment that already came
    keep: Path | None = None

    def assign(self, encoder_url: str, token: str) -> None:
        """Hand a pooled renderer to its session: from now on it dials that encoder."""
        self.encoder_url, self.token = encoder_url, token
        if self.keep is not None:
            self.keep.touch(mode=0o600)
            self.keep.write_text(json.dumps({"encoder": encoder_url, "token": token}))
        self.assigned.set()

    def resume(self) -> None:
        """A pooled renderer's container restarted after its assignment: take it up again."""
        if self.keep is not None and self.keep.is_file():
            url, token = parse_assignment(self.keep.read_bytes())
            self.encoder_url, self.token = url, token
            self.assigned.set()

    def _render_loop(self, jobs: queue.Queue, loop: asyncio.AbstractEventLoop, send) -> None:
        """The one thread that owns the GL context and the model."""
        self.backend.load()
        self.ready = True
        while True:
            job = jobs.get()
            if job is None:
                return
            kind, arrived, payload = job
            if kind == "move":
                self.backend.move(payload)
                continue
            r: p.FrameRequest = payload
            queued_ms = (time.monotonic() - arrived) * 1e3
            base = dict(index=r.index, eye=r.eye, tile=r.tile, pose_seq=r.pose_seq, queue_ms=queued_ms)
            if queued_ms > r.budget_ms:
                self.metrics.dropped += 1
                resp = p.FrameResponse(status=p.DROPPED, **base)
            else:
                try:
                    rgb, depth, gl_ms, nerf_ms, rays = self.backend.render(r)
                    resp = p.FrameResponse(status=p.OK, rgb=rgb, depth=depth, gl_ms=gl_ms, nerf_ms=nerf_ms, rays=rays,
                                           **base)
                    self.metrics.rendered += 1
                    self.metrics.render_ms_sum += gl_ms + nerf_ms
                except Exception as e:  # one bad frame must not take the renderer down
                    self.metrics.errors += 1
                    resp = p.FrameResponse(status=p.ERROR, rgb=f"render failed: {e}".encode(), **base)
            if not loop.is_closed():
                asyncio.run_coroutine_threadsafe(send(p.encode_response(resp)), loop)

    async def run(self, stop: asyncio.Event) -> None:
        """Stay connected to the encoder (reconnecting with backoff) until stop is set."""
        loop = asyncio.get_running_loop()
        jobs: queue.Queue = queue.Queue()
        ws_box: list = [None]

        async def send(data: bytes) -> None:
            ws = ws_box[0]
            if ws is not None and not ws.closed:
                try:
                    await ws.send_bytes(data)
                except ConnectionError:
                    pass

        worker = threading.Thread(target=self._render_loop, args=(jobs, loop, send), daemon=True)
        worker.start()
        if self.encoder_url:
            self.assigned.set()
        _, pending = await asyncio.wait({asyncio.ensure_future(self.assigned.wait()),
                                         asyncio.ensure_future(stop.wait())}, return_when=asyncio.FIRST_COMPLETED)
        for f in pending:  # a pooled renderer waits for its session, or for the end
            f.cancel()
        backoff, connected_once = 0.2, False
        async with ClientSession() as http:
            while not stop.is_set():
                if not self.ready:
                    await asyncio.sleep(0.05)
                    continue
                try:
                    headers = {"Authorization": f"Bearer {self.token}"}
                    if getattr(self.backend, "start", None):
                        headers[p.START_HEADER] = p.start_header(self.backend.start)
                    async with http.ws_connect(self.encoder_url, headers=headers, max_msg_size=1 << 20,
                                               heartbeat=10) as ws:
                        ws_box[0], backoff, connected_once = ws, 0.2, True
                        self.metrics.connected = True
                        await self._serve(ws, jobs, stop)
                except (TimeoutError, OSError, ConnectionError) as e:
                    if not stop.is_set():
                        print(f"renderer: encoder {self.encoder_url} unreachable ({e}); retrying", file=sys.stderr)
                finally:
                    ws_box[0] = None
                    self.metrics.connected = False
                    while not jobs.empty():  # requests of a closed connection are nobody's any more
                        try:
                            jobs.get_nowait()
                        except queue.Empty:
                            break
                if not stop.is_set():
                    await asyncio.sleep(backoff)
                    # a fresh session's encoder is often a second from up: retry briskly until first joined
                    backoff = min(backoff * 2, 5.0 if connected_once else 1.0)
        jobs.put(None)  # the render thread finishes its frame and ends before the loop does
        await loop.run_in_executor(None, worker.join, 30)

    async def _serve(self, ws, jobs: queue.Queue, stop: asyncio.Event) -> None:
        stopper = asyncio.ensure_future(stop.wait())
        try:
            while True:
                recv = asyncio.ensure_future(ws.receive())
                done, _ = await asyncio.wait({recv, stopper}, return_when=asyncio.FIRST_COMPLETED)
                if stopper in done:
                    recv.cancel()
                    await ws.close()
                    return
                msg = recv.result()
                if msg.type == WSMsgType.BINARY:
                    self.metrics.requests += 1
                    try:
                        jobs.put(("frame", time.monotonic(), p.decode_request(msg.data)))
                    except p.ProtocolError as e:
                        self.metrics.errors += 1
                        await ws.send_bytes(p.encode_response(p.FrameResponse(0, 0, (0, 0, 0, 0), p.ERROR,
                                                                              str(e).encode())))
                elif msg.type == WSMsgType.TEXT:
                    try:
                        m = p.decode_client(msg.data)
                        if isinstance(m, p.Move):
                            jobs.put(("move", time.monotonic(), m))
                    except p.ProtocolError:
                        self.metrics.errors += 1
                elif msg.type in (WSMsgType.CLOSE, WSMsgType.CLOSED, WSMsgType.CLOSING, WSMsgType.ERROR):
                    return
        finally:
            stopper.cancel()


ASSIGN_MAX_BYTES = 4096


def parse_assignment(body: bytes) -> tuple[str, str]:
    """POST /assign's body: {"encoder": "ws[s]://HOST:PORT/renderers", "token": "..."}. ValueError, said
    plainly, for anything else."""
    try:
        a = json.loads(body)
    except (ValueError, UnicodeDecodeError):
        raise ValueError("the assignment is not JSON") from None
    if not isinstance(a, dict) or set(a) != {"encoder", "token"}:
        raise ValueError('the assignment must be {"encoder": URL, "token": TOKEN}')
    url, token = a["encoder"], a["token"]
    if not (isinstance(url, str) and url.startswith(("ws://", "wss://")) and 8 < len(url) <= 512
            and url.isprintable() and " " not in url):
        raise ValueError("encoder must be a ws:// or wss:// URL of at most 512 characters")
    if not (isinstance(token, str) and 0 < len(token) <= 256 and token.isprintable()):
        raise ValueError("token must be 1 to 256 printable characters")
    return url, token


def http_app(daemon: Daemon) -> web.Application:
    async def healthz(_):
        return web.Response(text="ok\n" if daemon.ready else "loading\n", status=200 if daemon.ready else 503)

    async def metrics(_):
        return web.Response(text=daemon.metrics.text(), content_type="text/plain")

    async def assign(request: web.Request) -> web.Response:
        given = request.headers.get("Authorization", "").removeprefix("Bearer ")
        if not hmac.compare_digest(given.encode(), daemon.pool_token.encode()):
            return web.Response(status=401, text="/assign needs Authorization: Bearer POOL_TOKEN\n")
        try:
            url, token = parse_assignment(await request.read())  # whole, at most client_max_size (else 413)
        except ValueError as e:
            return web.Response(status=400, text=f"{e}\n")
        # no await from here on: two requests cannot both pass this check
        if daemon.assigned.is_set():
            same = url == daemon.encoder_url and hmac.compare_digest(token.encode(), daemon.token.encode())
            # the same assignment again (its first answer was lost) is done; another one is refused
            return web.json_response({"assigned": True}) if same else web.Response(
                status=409, text="already assigned to another session\n")
        daemon.assign(url, token)
        print(f"renderer: assigned to {url}", file=sys.stderr, flush=True)  # the URL only: never the token
        return web.json_response({"assigned": True})

    app = web.Application(client_max_size=ASSIGN_MAX_BYTES)
    app.add_routes([web.get("/healthz", healthz), web.get("/metrics", metrics)])
    if daemon.pool_token:
        app.add_routes([web.post("/assign", assign)])
    return app


async def serve(daemon: Daemon, host: str, port: int, stop: asyncio.Event) -> None:
    runner = web.AppRunner(http_app(daemon))
    await runner.setup()
    site = web.TCPSite(runner, host, port)
    await site.start()
    try:
        await daemon.run(stop)
    finally:
        await runner.cleanup()
