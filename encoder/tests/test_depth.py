"""Depth in the stream: what survives real H.264, what a renderer's garbage becomes, and who gets it."""

import asyncio
import json
import time

import numpy as np
from test_session import collect, hello
from test_stream import Stack, port  # noqa: F401 (port is a fixture)

from instantxr.encoder import depth
from instantxr.encoder.video import H264Decoder, H264Encoder
from instantxr.renderer import pattern
from instantxr.renderer.camera import Intrinsics, Tile, look_at
from instantxr.renderer.daemon import PatternBackend


def parallax_px(d_true: np.ndarray, d_got: np.ndarray, baseline: float = 0.1, focal: float = 300.0) -> np.ndarray:
    """How far a 10 cm head move would misplace each point given d_got for d_true (pixels at `focal`)."""
    inv = lambda d: np.where(np.isfinite(d), 1.0 / np.maximum(d, depth.NEAR), 0.0)  # noqa: E731
    return np.abs(inv(d_true) - inv(d_got)) * baseline * focal


def test_depth_through_h264_misplaces_a_moved_head_by_about_a_pixel():
    """The pattern world's two eyes (a board at 1.2 m before a cylinder at 6 m, bright bars on both) through
    libx264 at the session's crf 23, noise over the colour: read back from the decoded picture, the depth
    a 10 cm head move would put on screen at a 300 px focal length is off by under 0.4 px in the median
    and 1.5 px at the 95th percentile (one level is 0.55 px; the strip's own rounding is 0.27 px), and
    what had no depth reads as beyond 15 m (level 0 comes back as up to 3 in a transform block that a
    surface's edge shares)."""
    k = Intrinsics(180.0, 180.0, 160.0, 120.0, 320, 240)
    rgbs, depths = [], []
    for eye, x in enumerate((-0.032, 0.032)):
        rgb, d = pattern.render(k, look_at((x, 1.6, 0.0), (x + 0.3, 1.3, -1.0)), Tile(0, 0, 320, 240), eye)
        rgbs.append(rgb)
        depths.append(d)
    rgb, d = np.concatenate(rgbs, 1), np.concatenate(depths, 1).astype(np.float16)
    noisy = np.clip(rgb + np.random.default_rng(0).normal(0, 12, rgb.shape), 0, 255).astype(np.uint8)
    picture = np.concatenate([noisy, depth.strip(d, 320, 2)])
    enc, dec = H264Encoder(640, picture.shape[0], crf=23), H264Decoder()
    out = [f for _ in range(3) for f in dec.decode(enc.encode(picture)[0])]
    got = depth.unstrip(out[-1], 240, 320, 2)
    ys, xs = depth.samples(240), depth.samples(320)
    for e in range(2):
        truth = d[ys][:, e * 320 + xs].astype(np.float32)
        err = parallax_px(truth, got[e])
        board = truth < 2
        assert board.mean() > 0.1 and (~board & np.isfinite(truth)).mean() > 0.3, "both surfaces are in view"
        p50, p95 = np.percentile(err, [50, 95])
        assert p50 < 0.4 and p95 < 1.5, f"eye {e}: median {p50:.2f} px, 95th percentile {p95:.2f} px"
        empty = np.isinf(truth)
        assert empty.sum() > 100 and np.all(got[e][empty] > 15), "no depth reads as far: rotational there"


def test_levels_of_garbage_are_no_depth_and_nearer_than_near_clamps():
    d = np.array([np.nan, np.inf, -np.inf, -1.0, 0.0, 1e-30, 0.1, depth.NEAR, 1.0, 1e30, 6.0], np.float32)
    assert depth.levels(d).tolist() == [0, 0, 0, 0, 0, 219, 219, 219, 55, 0, 9]
    assert np.allclose(depth.metres(depth.grey(np.array([0, 1, 55, 219]))), [np.inf, 54.75, 0.25 * 219 / 55, 0.25])
    assert depth.levels(np.array([np.nan, np.inf, 1.0], np.float16)).tolist() == [0, 0, 55]


class GarbageDepth(PatternBackend):
    """A renderer whose depth is NaN in its left half and -inf below (a broken model, a bad driver)."""

    def render(self, r):
        rgb, d, gl, nerf, rays = super().render(r)
        d = np.frombuffer(d, np.float16).reshape(r.tile[3], r.tile[2]).copy()
        d[:, : r.tile[2] // 2] = np.nan
        d[r.tile[3] // 2 :] = -np.inf
        return rgb, d.tobytes(), gl, nerf, rays


def test_a_viewer_that_asks_gets_depth_garbage_arrives_as_none_and_others_stream_as_before(port):  # noqa: F811
    """A hello with "depth": true shapes a stream whose config describes a strip and whose pictures carry
    it; a renderer's NaN and -inf depths arrive as level 0 (no depth: the client reprojects those by rotation)
    and its good depths arrive; a session started without depth ignores the ask, and a viewer that does not
    ask gets the colour alone, as before."""
    asking = json.loads(hello(1))
    asking["depth"] = True

    async def run(backend, **cfg):
        stack = Stack(port, renderers=0, **cfg)
        async with stack:
            await stack.add_renderer(backend=backend)
            from aiohttp import ClientSession

            async with ClientSession() as http, http.ws_connect(f"ws://127.0.0.1:{port}/session") as ws:
                await ws.send_str(json.dumps(asking))
                with_depth = await collect(ws, 1.5)
                await ws.send_str(hello(1))
                without = await collect(ws, 1.5, seq0=1000)
        return with_depth, without

    (pk, texts), (pk2, texts2) = asyncio.run(run(GarbageDepth(5.0)))
    cfg = next(t for t in texts if t["type"] == "config")
    assert cfg["depth"] == depth.describe(120, 160) and cfg["height"] == 120 + cfg["depth"]["rows"]
    dec = H264Decoder()
    frames = [f for p in pk for f in dec.decode(p.payload)] if pk and pk[0].key else []
    assert frames, "frames came, starting with a key frame"
    got = depth.unstrip(frames[-1], 120, 160, 1)[0]
    ny, nx = got.shape
    assert np.all(np.isinf(got[:, : nx // 2 - 1])) and np.all(np.isinf(got[ny // 2 + 1 :])), "garbage is no depth"
    good = got[4 : ny // 2 - 1, nx // 2 + 1 :]  # below the top eighth, which has no depth
    post, bars = (good > 0.7) & (good < 0.9), (good > 15) & (good < 25)  # the post 0.8 m away, the bars 20 m
    assert np.all(post | bars) and post.any() and bars.any(), "the rest is the world's depth"
    cfg2 = next(t for t in texts2 if t["type"] == "config")
    assert "depth" not in cfg2 and cfg2["height"] == 120
    (_, texts3), _ = asyncio.run(run(PatternBackend(5.0), depth=False))
    assert "depth" not in next(t for t in texts3 if t["type"] == "config"), "--no-depth: the ask is ignored"


def test_a_stream_reshaped_while_its_frame_waits_for_the_encoder_loses_that_frame_not_the_session():
    """A page entering VR re-shapes the stream while a frame of the old shape waits for the encoder's thread.
    That frame is laid out by the views it was rendered for and then dropped as the old stream's. Before, the
    thread laid it out by the new views: an IndexError ended the stream loop, and the session streamed nothing
    more (the browser test met it entering VR)."""
    from instantxr.encoder import protocol as p
    from instantxr.encoder.scheduler import _Frame
    from instantxr.encoder.server import Session, SessionConfig

    def asking(eyes: int) -> p.Hello:
        m = json.loads(hello(eyes))
        m["depth"] = True
        return p.decode_client(json.dumps(m))

    async def run():
        s = Session(SessionConfig("session-token", "renderer-token", eye_width=160))
        s.on_hello(asking(2))
        h, w = s.shape
        s._pool.submit(lambda: (time.sleep(0.3), s.on_hello(asking(1))))  # the thread is busy; the page re-shapes
        s._out.append((_Frame(0, 0, 0.0, 0.0, set(), np.zeros((h, w, 3), np.uint8), np.ones((h, w), np.float16)),
                       0.0))
        s._out_ready.set()
        task = asyncio.create_task(s.stream())
        await asyncio.sleep(1.0)
        alive = not task.done()
        task.cancel()
        return alive, s.shape, (h, w)

    alive, now, before = asyncio.run(run())
    assert now != before and alive, "the stream loop survives the re-shape"
