"""The wire protocols, sans-I/O: bytes in, validated messages out, and back. No torch, no sockets.

Both the encoder and the renderer daemon import this one module. Every decoder raises
ProtocolError with a reason for anything malformed; callers turn it into an error reply
or a close, never a crash.

Renderer protocol (encoder <-> renderer, binary WebSocket messages, little-endian). A renderer joins with
"Authorization: Bearer <renderer token>" and, when it has a scene, "X-InstantXR-Start: x,y,z,yaw,pitch" (where
a desktop viewer should begin: the scene's first camera, XR metres and radians; the encoder has no scene):

    request  = "IXRQ" u16 version u16 reserved  u64 index  u64 pose_seq  u8 eye  u8 flags (1: the renderer may
               reuse its last frame, renderer/reuse.py)  u8[2] pad
               u32 tile x, y, w, h   u32 width, height   f64 fl_x, fl_y, cx, cy
               f64[16] camera-to-world (row-major, XR local-floor metres, OpenGL camera axes)
               f64 scene_time (s)   f64 budget_ms (drop the request if it cannot start within this)
               f32 fovea x, y (pixels of the eye image), f32 inset radius (pixels, 0: none), f32 stride (the
               surround's pixels per ray a side, 1..MAX_STRIDE: 1 renders every pixel; renderer/foveation.py)
    response = "IXRF" u16 version u16 status (0 ok, 1 dropped: past its budget, 2 error)
               u64 index  u64 pose_seq  u8 eye u8[3] pad  u32 tile x, y, w, h
               f32 queue_ms, gl_ms, nerf_ms   u32 rays (rendered for this tile)  u32 rgb_len  u32 depth_len
               rgb_len bytes RGB8 (tile rows top first), depth_len bytes float16 depth in metres
               along the camera axis (inf where nothing); an error carries a UTF-8 reason as rgb.

Client protocol (headset <-> encoder). Client to encoder, JSON text messages, at most
MAX_CLIENT_MESSAGE bytes; matrices are 16 numbers column-major, as WebXR and three.js give them:

    {"type": "hello", "version": 1, "token": str, "stats": bool (optional: per-frame timing wanted),
     "depth": bool (optional: the stream should carry depth, encoder/depth.py),
     "eyes": [{"viewport": [x, y, w, h], "projection": [16]}, ...]}         1 or 2 eyes
    {"type": "pose", "seq": int, "t": client clock ms, "eyes": [[16], ...]} world-from-eye per eye
    {"type": "keyframe"}
    {"type": "move", "asset": str, "translation": [3], "rotation": [4], "scale": number}

Encoder to client: JSON {"type": "config", "codec": str, "width", "height", "layout": "side-by-side",
"eyes": n, "projections": [[16], ...] (each eye's projection the stream is rendered with),
"start": {"position": [3], "yaw", "pitch"} (optional: where a desktop viewer begins, XR metres),
"depth": {"top", "rows", "scale", "near", "samples": [x, y]} (optional: the picture's colour is its top
`top` rows and each frame's depth is in the strip under it, as encoder/depth.py writes it)},
{"type": "error", "code": str, "message": str} (codes: bad-message, bad-token, hello-first,
session-ended), {"type": "renderers", "joined": n, "expected": m or null} (after the config, and whenever a
renderer joins or leaves: what a page says while it waits), and, after each video packet to a client that
asked for stats,
{"type": "timing", "index", "pose_seq", "arrival": epoch ms the pose reached the encoder,
"queue_ms" (arrival to request), "render_ms" (request to answer), "renderer_ms" (the renderer's own
time), "reorder_ms", "encode_ms", "sent": epoch ms}. The client clock `t` is the client's choice;
the web client uses epoch ms (performance.timeOrigin + now()), so on one machine the pose's way up
is arrival - t. Video as binary messages:

    "IXRV" u8 flags (1 = key frame, 2 = rendered for this client's own pose)  u8[3] pad  u32 index
    u64 pose_seq  f64 client clock ms echoed  u32 payload length, then the H.264 access unit (Annex B).
    Every client watching a session gets the same frames; only the one whose pose drove a frame may
    place it by its own pose history and count its motion-to-photon (pose sequences are per client).
"""

from __future__ import annotations

import json
import math
import os
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

VERSION = 1  # the client protocol's
RENDERER_VERSION = 2  # the renderer protocol's (2: foveation, reuse, rays rendered)
MAX_CLIENT_MESSAGE = 16 * 1024
MAX_SIDE = 8192  # pixels: larger images are refused, not allocated
MAX_ASPECT = 4.0  # a viewport more than this much taller than wide (or wider than tall) is not a display
TOKEN_ENV, RENDERER_TOKEN_ENV = "INSTANTXR_TOKEN", "INSTANTXR_RENDERER_TOKEN"  # never argv: ps shows argv


class ProtocolError(ValueError):
    """A malformed message; the text says what is wrong."""


# -- renderer protocol ---------------------------------------------------------------------------------

_REQ = struct.Struct("<4sHHQQBB2x4I2I4d16ddd4f")
_RESP = struct.Struct("<4sHHQQB3x4I3fIII")
OK, DROPPED, ERROR = 0, 1, 2
REUSE = 1  # request flag
MAX_STRIDE = 8.0  # a surround coarser than one ray per 8x8 pixels is mush
MAX_REPORTED_MS = 1e7  # a renderer's reported times: finite, not negative, under 3 hours (they steer scheduling)


@dataclass
class FrameRequest:
    index: int
    eye: int
    tile: tuple  # (x, y, w, h) pixels of the eye image
    width: int
    height: int
    intrinsics: tuple  # (fl_x, fl_y, cx, cy)
    c2w: np.ndarray  # [4, 4] XR metres
    scene_time: float = 0.0
    budget_ms: float = 1e9
    pose_seq: int = 0
    fovea: tuple = (0.0, 0.0, 0.0, 1.0)  # (x, y, radius, stride): the default renders every pixel
    flags: int = 0


@dataclass
class FrameResponse:
    index: int
    eye: int
    tile: tuple
    status: int = OK
    rgb: bytes = b""  # RGB8 rows, or the error reason
    depth: bytes = b""  # float16 metres
    queue_ms: float = 0.0
    gl_ms: float = 0.0
    nerf_ms: float = 0.0
    pose_seq: int = 0
    rays: int = 0  # rays rendered (the rest reused or interpolated)

    @property
    def error(self) -> str:
        return self.rgb.decode("utf-8", "replace") if self.status == ERROR else ""

    def image(self) -> np.ndarray:
        return np.frombuffer(self.rgb, np.uint8).reshape(self.tile[3], self.tile[2], 3)

    def depth_m(self) -> np.ndarray:
        return np.frombuffer(self.depth, np.float16).reshape(self.tile[3], self.tile[2]).astype(np.float32)


def rigid(m, where: str, tol: float = 1e-3) -> np.ndarray:
    """A finite rigid 4x4 (rotation + translation, last row 0 0 0 1) or ProtocolError."""
    try:
        m = np.asarray(m, dtype=np.float64).reshape(4, 4)
    except (TypeError, ValueError) as e:
        raise ProtocolError(f"{where}: not 16 numbers") from e
    if not np.all(np.isfinite(m)):
        raise ProtocolError(f"{where}: NaN or inf")
    if np.abs(m).max() > 1e6:  # a million metres: no room, and the rigidity check below would overflow
        raise ProtocolError(f"{where}: values beyond 1e6")
    r = m[:3, :3]
    if not np.allclose(m[3], [0, 0, 0, 1], atol=tol) or not np.allclose(r.T @ r, np.eye(3), atol=tol) or \
            np.linalg.det(r) < 0:
        raise ProtocolError(f"{where}: not a rigid transform")
    return m


def encode_request(r: FrameRequest) -> bytes:
    c2w = np.asarray(r.c2w, np.float64).reshape(16)
    return _REQ.pack(b"IXRQ", RENDERER_VERSION, 0, r.index, r.pose_seq, r.eye, r.flags, *r.tile, r.width, r.height,
                     *r.intrinsics, *c2w, r.scene_time, r.budget_ms, *r.fovea)


def _check_tile(tile, width: int, height: int) -> None:
    x, y, w, h = tile
    if not (0 < width <= MAX_SIDE and 0 < height <= MAX_SIDE):
        raise ProtocolError(f"image size {width}x{height} outside 1..{MAX_SIDE}")
    if w <= 0 or h <= 0 or x + w > width or y + h > height:
        raise ProtocolError(f"tile {tuple(tile)} is not inside the {width}x{height} image")


def _unpack_header(layout: struct.Struct, data: bytes, magic: bytes, what: str) -> tuple:
    """The fixed header of a renderer-protocol message, its magic and version checked (first: a peer of
    another version is told so, not that its message is short)."""
    if len(data) >= 6:
        found, version = struct.unpack_from("<4sH", data)
        if found != magic:
            raise ProtocolError(f"not a {what}")
        if version != RENDERER_VERSION:
            raise ProtocolError(f"{what}: protocol version {version}, this side speaks {RENDERER_VERSION}")
    if len(data) < layout.size:
        raise ProtocolError(f"{what} truncated ({len(data)} bytes, the header alone is {layout.size})")
    return layout.unpack_from(data)


def decode_request(data: bytes) -> FrameRequest:
    f = _unpack_header(_REQ, data, b"IXRQ", "frame request")
    if len(data) != _REQ.size:
        raise ProtocolError(f"frame request is {len(data)} bytes, expected {_REQ.size}")
    index, seq, eye, flags = f[3:7]
    if eye > 1:
        raise ProtocolError(f"eye {eye}: a stream has one or two")
    tile, (width, height), intr = f[7:11], f[11:13], f[13:17]
    _check_tile(tile, width, height)
    if not all(math.isfinite(v) for v in intr) or intr[0] <= 0 or intr[1] <= 0:
        raise ProtocolError(f"invalid intrinsics {intr}")
    c2w = rigid(f[17:33], "camera-to-world")
    scene_time, budget = f[33], f[34]
    if not (math.isfinite(scene_time) and budget > 0):
        raise ProtocolError("scene time must be finite and the budget positive")
    return FrameRequest(index, eye, tuple(tile), width, height, tuple(intr), c2w, scene_time, budget, seq,
                        _fovea(f[35:39], width, height), flags & REUSE)


def _fovea(f, width: int, height: int) -> tuple:
    x, y, radius, stride = f
    if not all(math.isfinite(v) for v in f):
        raise ProtocolError("fovea: NaN or inf")
    if not (-width <= x <= 2 * width and -height <= y <= 2 * height and 0 <= radius <= 2 * max(width, height)):
        raise ProtocolError(f"fovea ({x:g}, {y:g}) radius {radius:g} is not near the {width}x{height} image")
    if not 1.0 <= stride <= MAX_STRIDE:
        raise ProtocolError(f"foveation stride {stride:g} outside 1..{MAX_STRIDE:g}")
    return (x, y, radius, stride)


def response_limit(pixels: int) -> int:
    """The largest frame response that can carry a tile of `pixels` (RGB8 + float16 depth)."""
    return _RESP.size + 5 * pixels


def encode_response(r: FrameResponse) -> bytes:
    head = _RESP.pack(b"IXRF", RENDERER_VERSION, r.status, r.index, r.pose_seq, r.eye, *r.tile, r.queue_ms, r.gl_ms,
                      r.nerf_ms, r.rays, len(r.rgb), len(r.depth))
    return head + r.rgb + r.depth


def decode_response(data: bytes) -> FrameResponse:
    f = _unpack_header(_RESP, data, b"IXRF", "frame response")
    status, index, seq, eye = f[2:6]
    tile, (q, g, n), (rays, n_rgb, n_depth) = tuple(f[6:10]), f[10:13], f[13:16]
    if len(data) != _RESP.size + n_rgb + n_depth:
        raise ProtocolError(f"frame response is {len(data)} bytes, its header says {_RESP.size + n_rgb + n_depth}")
    rgb = data[_RESP.size : _RESP.size + n_rgb]
    depth = data[_RESP.size + n_rgb :]
    if not all(math.isfinite(v) and 0 <= v <= MAX_REPORTED_MS for v in (q, g, n)):
        raise ProtocolError(f"frame response times {q:g}, {g:g}, {n:g} ms are not 0..{MAX_REPORTED_MS:g}")
    if status == OK:
        x, y, w, h = tile
        if n_rgb != w * h * 3 or n_depth != w * h * 2:
            raise ProtocolError(f"frame response for a {w}x{h} tile carries {n_rgb} RGB and {n_depth} depth bytes")
        if rays > w * h:
            raise ProtocolError(f"frame response for a {w}x{h} tile says {rays} rays were rendered")
    elif status not in (DROPPED, ERROR):
        raise ProtocolError(f"unknown status {status}")
    return FrameResponse(index, eye, tile, status, rgb, depth, q, g, n, seq, rays)


# -- client protocol -----------------------------------------------------------------------------------

_VIDEO = struct.Struct("<4sB3xIQdI")
KEY, OWN_POSE = 1, 2


@dataclass
class Eye:
    viewport: tuple  # (x, y, w, h) in the client's framebuffer
    projection: np.ndarray  # [4, 4] row-major


@dataclass
class Hello:
    token: str
    eyes: list[Eye]
    stats: bool = False
    depth: bool = False  # it reprojects with depth: the stream it shapes carries each frame's depth


@dataclass
class Pose:
    seq: int
    t: float  # client clock, ms
    eyes: list[np.ndarray]  # world-from-eye [4, 4] row-major, XR metres


@dataclass
class KeyframeRequest:
    pass


@dataclass
class Move:
    asset: str
    translation: tuple | None
    rotation: tuple | None
    scale: float | None


def _numbers(v, n: int, where: str) -> list[float]:
    if not isinstance(v, list) or len(v) != n or not all(
            isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
        raise ProtocolError(f"{where}: expected {n} numbers")
    if not all(math.isfinite(x) for x in v):
        raise ProtocolError(f"{where}: NaN or inf")
    return [float(x) for x in v]


def _column_major(v, where: str) -> np.ndarray:
    return np.asarray(_numbers(v, 16, where)).reshape(4, 4).T


def decode_client(text) -> Hello | Pose | KeyframeRequest | Move:
    """One client message (a str, or bytes that must be UTF-8 JSON)."""
    if isinstance(text, (bytes, bytearray)):
        if len(text) > MAX_CLIENT_MESSAGE:
            raise ProtocolError(f"message of {len(text)} bytes, the limit is {MAX_CLIENT_MESSAGE}")
        try:
            text = bytes(text).decode("utf-8")
        except UnicodeDecodeError as e:
            raise ProtocolError("message is not UTF-8 JSON") from e
    if len(text) > MAX_CLIENT_MESSAGE:
        raise ProtocolError(f"message of {len(text)} characters, the limit is {MAX_CLIENT_MESSAGE}")
    try:
        m = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as e:
        raise ProtocolError("message is not JSON") from e
    if not isinstance(m, dict) or not isinstance(m.get("type"), str):
        raise ProtocolError('message must be an object with a "type"')
    kind = m["type"]
    if kind == "pose":
        seq, t, eyes = m.get("seq"), m.get("t"), m.get("eyes")
        if not isinstance(seq, int) or isinstance(seq, bool) or seq < 0:
            raise ProtocolError("pose.seq must be a non-negative integer")
        t = _numbers([t], 1, "pose.t")[0]
        if not isinstance(eyes, list) or not 1 <= len(eyes) <= 2:
            raise ProtocolError("pose.eyes must hold 1 or 2 matrices")
        return Pose(seq, t, [rigid(_column_major(e, f"pose.eyes[{i}]"), f"pose.eyes[{i}]")
                             for i, e in enumerate(eyes)])
    if kind == "hello":
        if m.get("version") != VERSION:
            raise ProtocolError(f"client protocol version {m.get('version')!r}, this encoder speaks {VERSION}")
        token, eyes = m.get("token"), m.get("eyes")
        if not isinstance(token, str):
            raise ProtocolError("hello.token must be a string")
        if not isinstance(eyes, list) or not 1 <= len(eyes) <= 2:
            raise ProtocolError("hello.eyes must describe 1 or 2 eyes")
        out = []
        for i, e in enumerate(eyes):
            if not isinstance(e, dict):
                raise ProtocolError(f"hello.eyes[{i}] must be an object")
            vp = _numbers(e.get("viewport"), 4, f"hello.eyes[{i}].viewport")
            if min(vp[2], vp[3]) < 1 or max(vp[2], vp[3]) > MAX_SIDE:
                raise ProtocolError(f"hello.eyes[{i}].viewport size outside 1..{MAX_SIDE}")
            if max(vp[2] / vp[3], vp[3] / vp[2]) > MAX_ASPECT:
                raise ProtocolError(f"hello.eyes[{i}].viewport {vp[2]:g}x{vp[3]:g}: aspect beyond 1:{MAX_ASPECT:g}")
            proj = _column_major(e.get("projection"), f"hello.eyes[{i}].projection")
            if abs(proj[3, 2] + 1) > 1e-6 or proj[0, 0] <= 0 or proj[1, 1] <= 0:
                raise ProtocolError(f"hello.eyes[{i}].projection is not a perspective projection")
            out.append(Eye(tuple(int(v) for v in vp), proj))
        stats, depth = m.get("stats", False), m.get("depth", False)
        if not isinstance(stats, bool) or not isinstance(depth, bool):
            raise ProtocolError("hello.stats and hello.depth must be true or false")
        return Hello(token, out, stats, depth)
    if kind == "keyframe":
        return KeyframeRequest()
    if kind == "move":
        name = m.get("asset")
        if not isinstance(name, str) or not name:
            raise ProtocolError("move.asset must name an asset")
        t = tuple(_numbers(m["translation"], 3, "move.translation")) if "translation" in m else None
        r = tuple(_numbers(m["rotation"], 4, "move.rotation")) if "rotation" in m else None
        s = _numbers([m["scale"]], 1, "move.scale")[0] if "scale" in m else None
        if r is not None and math.hypot(*r) < 1e-6:
            raise ProtocolError("move.rotation is a zero quaternion")
        if s is not None and s <= 0:
            raise ProtocolError("move.scale must be positive")
        return Move(name, t, r, s)
    raise ProtocolError(f"unknown message type {kind!r}")


def intrinsics_from_projection(proj: np.ndarray, w: int, h: int) -> tuple:
    """(fl_x, fl_y, cx, cy) in pixels of a w x h image from an OpenGL projection (camera.gl_projection's inverse)."""
    return (proj[0, 0] * w / 2, proj[1, 1] * h / 2, (1 - proj[0, 2]) * w / 2, (1 + proj[1, 2]) * h / 2)


class VideoPacket(NamedTuple):
    index: int
    key: bool
    pose_seq: int
    client_ms: float
    payload: bytes
    own: bool = False


def encode_video(index: int, key: bool, pose_seq: int, client_ms: float, payload: bytes, own: bool = False) -> bytes:
    flags = (KEY if key else 0) | (OWN_POSE if own else 0)
    return _VIDEO.pack(b"IXRV", flags, index, pose_seq, client_ms, len(payload)) + payload


def decode_video(data: bytes) -> VideoPacket:
    if len(data) < _VIDEO.size:
        raise ProtocolError("video packet truncated")
    magic, flags, index, seq, client_ms, n = _VIDEO.unpack_from(data)
    if magic != b"IXRV" or len(data) != _VIDEO.size + n:
        raise ProtocolError("not a video packet, or its length is wrong")
    return VideoPacket(index, bool(flags & KEY), seq, client_ms, data[_VIDEO.size :], bool(flags & OWN_POSE))


START_HEADER = "X-InstantXR-Start"


def read_token(path: str | None, env: str, environ=None) -> str:
    """A token from a file (a mounted Secret) or the environment, never the command line. ValueError when
    there is none or it is blank."""
    environ = os.environ if environ is None else environ
    if path:
        try:
            token = Path(path).read_text(encoding="utf-8").strip()
        except (OSError, UnicodeDecodeError) as e:
            raise ValueError(f"cannot read the token file {path}: {e.__class__.__name__}") from None
    else:
        token = environ.get(env, "").strip()
    if not token:
        raise ValueError(f"no token: set {env} or give a token file")
    return token


def start_header(start: dict) -> str:
    return ",".join(repr(float(v)) for v in [*start["position"], start["yaw"], start["pitch"]])


def parse_start(text: str) -> dict:
    """x,y,z,yaw,pitch (the renderer's header, the encoder's --start) as a config message's start."""
    try:
        v = [float(x) for x in text.split(",")]
    except ValueError:
        v = []
    if len(v) != 5 or not all(math.isfinite(x) for x in v):
        raise ProtocolError(f"a start view is five finite numbers x,y,z,yaw,pitch, not {text[:80]!r}")
    return {"position": v[:3], "yaw": v[3], "pitch": v[4]}


def config_message(codec: str, width: int, height: int, projections: list, start: dict | None = None,
                   depth: dict | None = None) -> str:
    """width x height is the coded picture; with `depth` (encoder/depth.py's describe) its colour is the top
    depth["top"] rows and the depth strip is under it."""
    m = {"type": "config", "codec": codec, "width": width, "height": height, "layout": "side-by-side",
         "eyes": len(projections), "projections": [np.asarray(pr, float).T.reshape(16).tolist() for pr in projections]}
    if start:
        m["start"] = start
    if depth:
        m["depth"] = depth
    return json.dumps(m)


def timing_message(index: int, pose_seq: int, **stages: float) -> str:
    return json.dumps({"type": "timing", "index": index, "pose_seq": pose_seq,
                       **{k: round(v, 3) for k, v in stages.items()}})


def renderers_message(joined: int, expected: int | None) -> str:
    return json.dumps({"type": "renderers", "joined": joined, "expected": expected or None})


def error_message(code: str, message: str) -> str:
    return json.dumps({"type": "error", "code": code, "message": message})
