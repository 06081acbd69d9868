"""Rendering less: frame-to-frame reuse (renderer/reuse.py), foveation (renderer/foveation.py) and the planner
that combines them (renderer/planner.py), against worlds whose truth is known and against the trained room."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from instantxr.renderer import foveation, reuse
from instantxr.renderer.camera import Intrinsics, Tile, look_at, tile_rays
from instantxr.renderer.foveation import Fovea
from instantxr.renderer.nerf import kernels
from instantxr.renderer.planner import Payoff, Planner

K = Intrinsics(60.0, 60.0, 40.0, 32.0, 80, 64)


# -- a world of boxes, ray-cast exactly ------------------------------------------------------------------------

def cast(boxes: np.ndarray, k: Intrinsics, c2w: np.ndarray, tile: Tile | None = None):
    """Axis depth [h, w] (inf: nothing) and colour [h, w, 3] of boxes [b, 2, 3] (min, max corners): each box
    a colour that varies smoothly over it, so a resampled pixel is near but not exactly its truth."""
    t = tile or Tile.full(k)
    o, d, axis = tile_rays(k, torch.from_numpy(c2w), t)
    o, d, axis = o.numpy(), d.numpy(), axis.numpy()
    safe = np.where(np.abs(d) < 1e-12, 1e-12, d)
    t0 = (boxes[None, :, 0] - o[:, None]) / safe[:, None]
    t1 = (boxes[None, :, 1] - o[:, None]) / safe[:, None]
    near = np.minimum(t0, t1).max(-1)
    far = np.maximum(t0, t1).min(-1)
    hit = (far >= near) & (near > 0)
    tt = np.where(hit, near, np.inf)
    which = tt.argmin(1)
    dist = tt.min(1)
    x = o + d * np.where(np.isfinite(dist), dist, 0)[:, None]
    rgb = 0.5 + 0.4 * np.sin(x * 3.0 + which[:, None])
    rgb = np.where(np.isfinite(dist)[:, None], rgb, [0.1, 0.2, 0.3])
    depth = dist * axis
    return depth.reshape(t.h, t.w), rgb.reshape(t.h, t.w, 3)


def frame_of(boxes, k, c2w) -> reuse.Frame:
    depth, rgb = cast(boxes, k, c2w)
    h, w = depth.shape
    return reuse.Frame(k, Tile.full(k), c2w, torch.from_numpy(rgb).float(), torch.from_numpy(depth).float(),
                       torch.ones(h, w, dtype=torch.bool), torch.zeros(h, w, dtype=torch.long))


def room_with_boxes(seed: int) -> np.ndarray:
    """A closed room 8 x 4 x 8 and a few boxes in it, none nearer the cameras (at the origin) than 0.6."""
    rng = np.random.default_rng(seed)
    walls = [[[-4, -0.1, -4], [4, 0, 4]], [[-4, 4, -4], [4, 4.1, 4]], [[-4.1, 0, -4], [-4, 4, 4]],
             [[4, 0, -4], [4.1, 4, 4]], [[-4, 0, -4.1], [4, 4, -4]], [[-4, 0, 4], [4, 4, 4.1]]]
    boxes = []
    while len(boxes) < 5:
        c = rng.uniform([-3, 0.3, -3.5], [3, 3.5, -0.8])
        s = rng.uniform(0.1, 0.8, 3)
        if np.linalg.norm(c - [0, 1.6, 0]) - np.linalg.norm(s) > 0.6:
            boxes.append([c - s / 2, c + s / 2])
    return np.array(walls + boxes, np.float64)


def pose(x, y, z, yaw, pitch=0.0) -> np.ndarray:
    cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    m = np.eye(4)
    m[:3, :3] = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]]) @ np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])
    m[:3, 3] = [x, y, z]
    return m


# -- the depth test -------------------------------------------------------------------------------------------

@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), move=st.tuples(*[st.floats(-0.12, 0.12)] * 3),
       turn=st.tuples(st.floats(-0.3, 0.3), st.floats(-0.2, 0.2)))
def test_the_depth_test_never_accepts_a_pixel_whose_true_depth_differs(seed, move, turn):
    """Random rooms of boxes, random head moves within the reuse limits: every pixel the reprojection vouches
    for has the true depth of the new view (ray-cast) within the tolerance, and most of a small move's pixels
    are vouched for (the test is not trivially refusing everything)."""
    cfg = reuse.ReuseConfig()
    boxes = room_with_boxes(seed)
    old = pose(0, 1.6, 0, 0.0)
    new = pose(move[0], 1.6 + move[1], move[2], turn[0], turn[1])
    w = reuse.warp(frame_of(boxes, K, old), K, Tile.full(K), new, cfg)
    truth, _ = cast(boxes, K, new)
    ok = w.ok.numpy()
    got = w.depth.numpy()[ok]
    want = truth[ok]
    assert np.isfinite(want).all()  # a closed room: every ray ends on a wall
    rel = np.abs(got - want) / want
    assert rel.max(initial=0) <= cfg.tolerance, f"accepted a pixel {rel.max():.3f} off its true depth"
    if np.abs(move).max() < 0.02 and np.abs(turn).max() < 0.05:
        assert ok.mean() > 0.6


@pytest.mark.skipif(kernels.cpu_ext() is None, reason="fused CPU kernel did not build")
@pytest.mark.parametrize("cubic", [True, False])
def test_the_fused_reprojection_agrees_with_torch(cubic):
    """csrc/reuse_cpu.cpp's warp against the torch version, over rooms of boxes and head moves (translations
    bring in what the old view did not see, which the free-space test is for), with coarse pixels, asset
    pixels and ages in the old frame: the same pixels vouched for, with the same colour, depth, age."""
    rng = np.random.default_rng(0)
    cfg = reuse.ReuseConfig(cubic=cubic)
    checked = differ = 0
    for seed in range(8):
        boxes = room_with_boxes(seed)
        old = frame_of(boxes, K, pose(0, 1.6, 0, 0.0))
        old.reusable = torch.from_numpy(rng.uniform(size=(K.h, K.w)) > 0.05)  # some assets' pixels
        old.age = torch.from_numpy(rng.integers(0, 2 * cfg.refresh, (K.h, K.w)))
        old.coarse = torch.from_numpy(rng.uniform(size=(K.h, K.w)) > 0.7)
        old.rgb = old.rgb.half()
        c2w = pose(*rng.uniform(-0.2, 0.2, 3) + [0, 1.6, 0], rng.uniform(-0.2, 0.2), rng.uniform(-0.1, 0.1))
        fused = reuse.warp(old, K, Tile.full(K), c2w, cfg)
        with kernels.disabled():
            plain = reuse.warp(old, K, Tile.full(K), c2w, cfg)
        checked += int(plain.ok.sum())
        differ += int((fused.ok != plain.ok).sum())
        both = fused.ok & plain.ok
        torch.testing.assert_close(fused.rgb[both], plain.rgb[both], atol=1e-5, rtol=0)
        torch.testing.assert_close(fused.depth[both], plain.depth[both], atol=0, rtol=1e-5)
        assert torch.equal(fused.age[both], plain.age[both].long()) and torch.equal(fused.coarse[both],
                                                                                    plain.coarse[both])
    assert checked > 3000 and differ <= checked * 1e-3, (differ, checked)  # a rounding at a sample's boundary


def test_outlines_against_empty_space_keep_their_depth():
    """Boxes under an open sky (lego's case): a still head, and a small step, reuse outline pixels with the
    depth of their surface, never the sky's infinity beside them (a corner of no weight is not averaged in), and
    empty pixels as empty."""
    boxes = room_with_boxes(6)[6:]  # no walls: most rays see nothing
    old = pose(0, 1.6, 0, 0.0)
    for new, share in ((old, 0.99), (pose(0.01, 1.6, 0, 0.01), 0.3)):  # small boxes: edges are most of them
        w = reuse.warp(frame_of(boxes, K, old), K, Tile.full(K), new, reuse.ReuseConfig())
        truth, _ = cast(boxes, K, new)
        ok, got = w.ok.numpy(), w.depth.numpy()
        solid = np.isfinite(truth)
        assert solid.any() and (~solid).any() and ok[solid].mean() > share
        assert np.isfinite(got[ok & solid]).all()
        np.testing.assert_allclose(got[ok & solid], truth[ok & solid], rtol=0.05)
        assert np.isinf(got[ok & ~solid]).all()


def test_the_frustum_test_renders_what_a_translation_brings_in_from_outside_the_old_view():
    """A box just outside the old view, near the eye: a step sideways puts it in front of wall pixels the old
    frame saw. Those pixels are not vouched for (the new ray from min_depth on leaves the old frustum)."""
    cfg = reuse.ReuseConfig()
    walls = room_with_boxes(0)[:6]
    fov_edge = np.arctan(K.cx / K.fl_x)  # half the horizontal field of view
    x = 1.0 * np.tan(fov_edge) + 0.12  # 1 m ahead, just right of the old view's edge
    boxes = np.concatenate([walls, [[[x, 1.4, -1.1], [x + 0.1, 1.8, -1.0]]]])
    old, new = pose(0, 1.6, 0, 0.0), pose(0.2, 1.6, 0, 0.0)
    w = reuse.warp(frame_of(boxes, K, old), K, Tile.full(K), new, cfg)
    truth, _ = cast(boxes, K, new)
    box_pixels = truth < 1.2
    assert box_pixels.sum() > 20
    assert not w.ok.numpy()[box_pixels].any()
    wall_truth, _ = cast(walls, K, new)
    rel = np.abs(w.depth.numpy() - truth) / truth
    assert (rel[w.ok.numpy()] <= cfg.tolerance).all()
    assert w.ok.numpy()[~box_pixels].mean() > 0.3 and np.isfinite(wall_truth).all()


# -- the planner ------------------------------------------------------------------------------------------------

def eager() -> Planner:
    """A planner whose clock stands still: reprojecting costs nothing, so it always reprojects (what these tests
    check is what it reuses, not whether reusing pays)."""
    return Planner(reuse.ReuseConfig(), clock=lambda: 0.0)


def box_renderer(boxes, k, c2w, calls):
    depth, rgb = cast(boxes, k, c2w)
    d, c = torch.from_numpy(depth).float().reshape(-1), torch.from_numpy(rgb).float().reshape(-1, 3)

    def render(idx):
        calls.append(idx.clone())
        return {"rgb": c[idx], "depth": d[idx], "opacity": torch.isfinite(d[idx]).float(),
                "asset_weight": torch.zeros(len(idx))}
    return render


def test_a_still_head_costs_only_the_rolling_refresh_and_every_pixel_is_refreshed():
    boxes = room_with_boxes(3)
    planner, c2w, full = eager(), pose(0, 1.6, 0, 0.2), Fovea(K.cx, K.cy, 0.0, 1.0)
    seen = torch.zeros(K.h * K.w, dtype=torch.bool)
    first = planner.frame(0, K, Tile.full(K), c2w, full, box_renderer(boxes, K, c2w, []))
    assert first.rays == K.w * K.h
    cfg = planner.cfg
    for _ in range(cfg.refresh):
        calls = []
        out = planner.frame(0, K, Tile.full(K), c2w, full, box_renderer(boxes, K, c2w, calls))
        assert out.rays <= 2 * K.w * K.h / cfg.refresh
        seen[calls[0]] = True
    assert seen.all()  # within `refresh` frames of a still head every pixel was rendered again
    depth, rgb = cast(boxes, K, c2w)
    np.testing.assert_allclose(out.rgb.numpy(), rgb, atol=1 / 1024)  # kept in half precision: < 1/4 grey level


@pytest.mark.parametrize("ms_per_ray, reprojects", [(1e-5, False), (1e-2, True)])
def test_reuse_is_skipped_where_rendering_is_cheaper_than_reprojecting(ms_per_ray, reprojects, monkeypatch):
    """An injected clock: reprojection costs 10 ms a frame, rendering ms_per_ray. A cheap scene renders every
    ray but reprojects every PROBE-th frame, to measure again; a costly one reprojects every frame."""
    boxes = room_with_boxes(7)
    c2w = pose(0, 1.6, 0, 0.0)
    now = [0.0]
    warp = reuse.warp

    def slow_warp(*a):
        now[0] += 0.010
        return warp(*a)

    monkeypatch.setattr(reuse, "warp", slow_warp)
    planner = Planner(reuse.ReuseConfig(), clock=lambda: now[0])
    full = Fovea(0.0, 0.0, 0.0, 1.0)
    render = box_renderer(boxes, K, c2w, [])

    def costly(idx):
        now[0] += ms_per_ray * idx.numel() / 1e3
        return render(idx)

    rays = [planner.frame(0, K, Tile.full(K), c2w, full, costly).rays for _ in range(2 * Payoff.PROBE + 2)]
    full_frames = sum(r == K.w * K.h for r in rays[1:])
    if reprojects:
        assert full_frames == 0
    else:
        assert full_frames >= 2 * Payoff.PROBE - 3 and min(rays) < K.w * K.h / 4  # the probes still reproject


def striped_wall(k, c2w, period_px: float, calls=None):
    """A wall at z = -4 whose colour is stripes `period_px` pixels wide as the cameras at z = 0 see it: detail
    near the resolution's limit, which resampling blurs."""
    o, d, axis = (a.numpy() for a in tile_rays(k, torch.from_numpy(c2w)))
    t = (-4.0 - o[:, 2]) / d[:, 2]
    x = o[:, 0] + d[:, 0] * t
    phase = 2 * np.pi * x / (period_px * 4.0 / k.fl_x)
    c = torch.from_numpy(np.stack([0.5 + 0.4 * np.sin(phase), 0.5 + 0.4 * np.cos(phase), np.full_like(x, 0.5)],
                                  -1)).float()
    z = torch.from_numpy(t * axis).float()

    def render(idx):
        if calls is not None:
            calls.append(idx.clone())
        return {"rgb": c[idx], "depth": z[idx], "opacity": torch.ones(len(idx)), "asset_weight": torch.zeros(len(idx))}
    return render, c.reshape(k.h, k.w, 3)


@pytest.mark.parametrize("cubic", [True, False])
def test_reused_colour_stays_sharp_over_many_reprojections(cubic):
    """A head drifting sideways a third of a pixel a frame: each reused pixel is resampled every frame. The
    clamped cubic keeps stripes 10 pixels wide under 6 grey levels off on average after 12 frames (3.7
    measured); bilinear, as before, blurs them 16 off (the measure fails for it: the case that shows the test
    can fail)."""
    cfg = reuse.ReuseConfig(refresh=64, cubic=cubic)  # the refresh would hide the blur: it renders 1/64 a frame
    planner, full = Planner(cfg, clock=lambda: 0.0), Fovea(K.cx, K.cy, 0.0, 1.0)
    step = 4.0 / K.fl_x / 3
    for i in range(13):
        c2w = pose(i * step, 0.0, 0.0, 0.0)
        calls = []
        render, truth = striped_wall(K, c2w, 10.0, calls)
        out = planner.frame(0, K, Tile.full(K), c2w, full, render)
    rendered = torch.zeros(K.h * K.w, dtype=torch.bool)
    rendered[calls[0]] = True
    reused = ~rendered.reshape(K.h, K.w)
    assert reused.float().mean() > 0.8
    err = float((out.rgb - truth).abs()[reused].mean()) * 255
    assert (err < 6) == cubic, f"mean error {err:.1f} grey levels"


@pytest.mark.parametrize("accumulate", [True, False])
def test_a_foveated_surround_is_reused_coarse_but_never_inside_the_inset(accumulate):
    """A head turning 6 pixels a frame, foveated: the surround's interpolated pixels are kept and
    reused, so the next frame renders a fraction of the lattice again (as before, with only rays kept, nearly
    all of it: an interpolated pixel beside each lattice ray spoils its reuse); the surround that moves into the
    inset is rendered, so the inset is within a few grey levels of the truth (a reused ray's resampling) while
    the surround is off by the lattice's interpolation."""
    cfg = reuse.ReuseConfig(accumulate=accumulate)
    planner, f = Planner(cfg, clock=lambda: 0.0), Fovea(K.cx, K.cy, 14.0, 3.0)
    inset = foveation.inset_mask(Tile.full(K), f)
    rays = []
    for i in range(3):
        c2w = pose(0.0, 0.0, 0.0, i * 6 / K.fl_x)
        render, truth = striped_wall(K, c2w, 10.0)
        out = planner.frame(0, K, Tile.full(K), c2w, f, render)
        rays.append(out.rays)
        err = (out.rgb - truth).abs().amax(-1) * 255
        assert float(err[inset].max()) < 4, f"frame {i}: the inset is {float(err[inset].max()):.1f} grey levels off"
    assert float(err[~inset].max()) > 8  # the surround is coarse: the check above would see a coarse pixel
    assert (max(rays[1:]) < 0.6 * rays[0]) == accumulate, rays


def test_a_coarse_pixel_across_an_edge_is_never_kept():
    """Rooms of boxes, a head turning 3 pixels a frame, foveated: after 6 frames, hardly any pixel is worse than
    a fresh foveated render's by more than a tenth (an interpolation across a box's edge, kept and moved on,
    would be: with every interpolated pixel kept, 1.4% of them are)."""
    worse = []
    for seed in range(6):
        boxes = room_with_boxes(seed)
        planner, f = eager(), Fovea(K.cx, K.cy, 14.0, 3.0)
        for i in range(6):
            c2w = pose(0.0, 1.6, 0.0, i * 3 / K.fl_x)
            out = planner.frame(0, K, Tile.full(K), c2w, f, box_renderer(boxes, K, c2w, []))
        fresh = Planner(None).frame(0, K, Tile.full(K), c2w, f, box_renderer(boxes, K, c2w, []))
        truth = torch.from_numpy(cast(boxes, K, c2w)[1]).float()
        err, fresh_err = ((x.rgb - truth).abs().amax(-1) for x in (out, fresh))
        worse.append(float((err > fresh_err + 0.1).float().mean()))
    assert np.mean(worse) < 0.004, worse


def test_a_pose_jump_beyond_the_reuse_limit_renders_a_full_frame():
    boxes = room_with_boxes(4)
    planner, full = eager(), Fovea(K.cx, K.cy, 0.0, 1.0)
    a, b = pose(0, 1.6, 0, 0.0), pose(0, 1.6, 0, np.radians(planner.cfg.max_turn_deg + 1))
    planner.frame(0, K, Tile.full(K), a, full, box_renderer(boxes, K, a, []))
    assert planner.frame(0, K, Tile.full(K), b, full, box_renderer(boxes, K, b, [])).rays == K.w * K.h
    c = pose(planner.cfg.max_move + 0.01, 1.6, 0, np.radians(planner.cfg.max_turn_deg + 1))
    assert planner.frame(0, K, Tile.full(K), c, full, box_renderer(boxes, K, c, [])).rays == K.w * K.h


def test_foveated_frame_inset_is_exact_and_the_surround_is_the_lattice_interpolated():
    boxes = room_with_boxes(5)
    c2w = pose(0, 1.6, 0, 0.3)
    depth, rgb = cast(boxes, K, c2w)
    f = Fovea(30.0, 36.0, 18.0, 3.0)
    out = Planner(None).frame(0, K, Tile.full(K), c2w, f, box_renderer(boxes, K, c2w, []))
    rays, rows, cols = foveation.ray_mask(Tile.full(K), f)
    inset = foveation.inset_mask(Tile.full(K), f)
    assert out.rays == int(rays.sum()) < K.w * K.h / 2
    assert torch.equal(out.rgb[inset], torch.from_numpy(rgb).float()[inset])  # bit for bit
    assert torch.equal(out.rgb[rays], torch.from_numpy(rgb).float()[rays])
    # The rest is exactly the lattice's interpolation (the clamped cubic): no error but the resolution's.
    lattice_only = foveation.fill(torch.from_numpy(rgb).float(), rows, cols, cubic=True)
    np.testing.assert_allclose(out.rgb[~rays].numpy(), lattice_only[~rays].numpy(), atol=1e-6)


@pytest.mark.parametrize("stride", [2.0, 3.0, 2.7])
def test_the_cubic_fill_is_closer_on_curves_exact_on_ramps_and_never_overshoots_an_edge(stride):
    rows = cols = foveation.lattice(0, 64, stride)
    y, x = torch.meshgrid(torch.arange(64.0), torch.arange(64.0), indexing="ij")
    curved = torch.stack([torch.sin(x / 5) * torch.cos(y / 7), (x - 30) ** 2 / 900, torch.cos((x + y) / 6)], -1)
    err = {c: float((foveation.fill(curved, rows, cols, cubic=c) - curved).pow(2).mean()) for c in (False, True)}
    assert err[True] < 0.6 * err[False], err
    ramp = (0.01 * x + 0.02 * y)[..., None]
    inner = slice(int(2 * stride) + 1, 64 - int(2 * stride) - 1)  # the end taps repeat: a ramp bends there
    if stride == int(stride):  # evenly spaced lattice: the cubic reproduces a linear function
        np.testing.assert_allclose(foveation.fill(ramp, rows, cols, cubic=True)[inner, inner], ramp[inner, inner],
                                   atol=1e-5)
    step = (x >= 31.5).float()[..., None].expand(64, 64, 3).contiguous()
    filled = foveation.fill(step, rows, cols, cubic=True)
    assert float(filled.min()) >= 0.0 and float(filled.max()) <= 1.0  # clamped: no ringing past either side


def test_a_fractional_stride_lattice_covers_tile_edges_and_bands_agree():
    for stride in (1.0, 1.5, 2.0, 2.7, 4.0):
        full = foveation.lattice(0, 64, stride)
        assert full[0] == 0 and full[-1] == 63 and (full.diff() > 0).all()
        assert full.diff().max() <= int(np.ceil(stride))
        top, bottom = foveation.lattice(0, 30, stride), foveation.lattice(30, 34, stride)
        inner = set(full.tolist()) - {0, 63}
        assert inner <= set(top.tolist()) | {30 + b for b in bottom.tolist()}


# -- the renderer daemon's backend, with the trained room and an asset ----------------------------------------

def request(k, c2w, scene_time=0.0, flags=None, fovea=None):
    from instantxr.encoder import protocol as p

    return p.FrameRequest(index=1, eye=0, tile=(0, 0, k.w, k.h), width=k.w, height=k.h,
                          intrinsics=(k.fl_x, k.fl_y, k.cx, k.cy), c2w=c2w, scene_time=scene_time, budget_ms=1e9,
                          fovea=fovea or (k.cx, k.cy, 0.0, 1.0), flags=p.REUSE if flags is None else flags)


def image(resp_rgb: bytes, k) -> np.ndarray:
    return np.frombuffer(resp_rgb, np.uint8).reshape(k.h, k.w, 3).astype(np.int16)


@pytest.fixture
def room_with_asset(trained_scene, dataset, tmp_path_factory):
    """The trained room with glTF's BoxAnimated standing on the table."""
    from instantxr.renderer.assets.placement import Placement, write_placements

    scene = tmp_path_factory.mktemp("reuse") / "scene"
    shutil.copytree(trained_scene, scene)
    (scene / "assets").mkdir(exist_ok=True)
    shutil.copy(dataset("gltf") / "BoxAnimated.glb", scene / "assets" / "box.glb")
    write_placements(scene, [Placement("box", "assets/box.glb", translation=(0.0, 0.95, 0.0), scale=0.25)])
    return scene


def fresh_render(scene, req):
    from instantxr.renderer.daemon import SceneBackend

    b = SceneBackend(scene, reuse=False)
    b.load()
    return b.render(req)


def test_reuse_never_shows_a_stale_asset_animated_or_moved(room_with_asset):
    """BoxAnimated plays, then is moved aside mid-session, while the head stays still (reuse at its most
    eager). Where the asset is and where it was, every frame equals a fresh render's; the rest of the frame
    is reused (few rays)."""
    from instantxr.encoder import protocol as p
    from instantxr.renderer.daemon import SceneBackend

    k = Intrinsics(48.0, 48.0, 32.0, 24.0, 64, 48)
    c2w = look_at((0.0, 1.5, 1.2), (0.0, 0.9, 0.0))
    backend = SceneBackend(room_with_asset, clock=lambda: 0.0)  # a still clock: reprojection always pays
    backend.load()
    prev_cover = None
    for i, t in enumerate((0.0, 0.4, 0.8, 1.2, 1.6)):
        if i == 3:
            backend.move(p.Move("box", (0.5, 0.95, 0.0), None, None))
        req = request(k, c2w, scene_time=t)
        rgb, _, _, _, rays = backend.render(req)
        layer = backend.hybrid.draw_assets(Intrinsics(*req.intrinsics, k.w, k.h), scene_pose_of(backend, c2w), t)
        cover = layer.alpha > 0
        truth_backend = SceneBackend(room_with_asset, reuse=False)
        truth_backend.load()
        if i >= 3:
            truth_backend.move(p.Move("box", (0.5, 0.95, 0.0), None, None))
        truth = image(truth_backend.render(req)[0], k)
        got = image(rgb, k)
        check = cover if prev_cover is None else cover | prev_cover
        assert cover.sum() > 30
        np.testing.assert_array_equal(got[check], truth[check])
        if i:  # the rest reused
            assert rays < 0.6 * k.w * k.h
        prev_cover = cover


def scene_pose_of(backend, c2w):
    from instantxr.renderer.daemon import scene_pose

    return scene_pose(c2w, backend.hybrid.manifest.scene_from_xr)


def test_reuse_in_the_trained_room_is_close_to_a_fresh_render(trained_scene):
    """A small head move in the trained room: about half the pixels its last frame could vouch for (real
    surfaces or empty space, not beside a depth edge) are reused, slanted floor and table included (the rest
    land beside a pixel that depth noise marks as an edge, or are refreshed), and the frame is within a few grey
    levels of a fresh render's (the colour is resampled). A half see-through ray is never reused, so
    the share is of the rest."""
    from instantxr.renderer.daemon import SceneBackend

    k = Intrinsics(48.0, 48.0, 32.0, 24.0, 64, 48)
    backend = SceneBackend(trained_scene, clock=lambda: 0.0)
    backend.load()
    a, b = look_at((0.0, 1.5, 1.2), (0.0, 0.9, 0.0)), look_at((0.02, 1.5, 1.19), (0.02, 0.9, 0.0))
    backend.render(request(k, a))
    old = next(iter(backend.planner.histories.values()))
    vouchable = int((old.reusable & ~reuse.discontinuous(old.depth, backend.planner.cfg.tolerance)).sum())
    rgb, _, _, _, rays = backend.render(request(k, b))
    truth = image(fresh_render(trained_scene, request(k, b))[0], k)
    err = np.abs(image(rgb, k) - truth)
    assert vouchable > 0.3 * k.w * k.h
    assert k.w * k.h - rays >= 0.45 * vouchable
    assert np.median(err) <= 2 and np.percentile(err, 99) < 40
