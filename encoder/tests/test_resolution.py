"""Foveation levels and dynamic resolution (encoder/resolution.py), with renderers of known cost."""

import numpy as np
import pytest

from instantxr.encoder import protocol as p
from instantxr.encoder.resolution import LEVELS, Resolution, ResolutionConfig
from instantxr.encoder.scheduler import Scheduler, SchedulerConfig, View


def frame_ms(stride: float, full_ms: float, inset: float = 0.0) -> float:
    """A renderer whose time is its rays: the inset's share at full resolution, the rest 1/stride^2 of it."""
    return full_ms * (inset + (1 - inset) / stride**2)


def run(res: Resolution, full_ms: float, renderers: int, fps: float, frames: int, inset: float = 0.0) -> list:
    strides = []
    for _ in range(frames):
        res.observe(frame_ms(res.stride, full_ms, inset), renderers, 1 / fps)
        strides.append(res.stride)
    return strides


def test_dynamic_resolution_settles_on_a_stride_that_holds_the_rate_and_stays_there():
    """Frames that cost 3x the interval at full resolution: the stride grows until a frame fits, then holds
    (hysteresis: no change over the last hundred frames), and the frame fits the interval."""
    res = Resolution(ResolutionConfig(dynamic=True))
    strides = run(res, full_ms=3 * 1000 / 30, renderers=1, fps=30, frames=300)
    final = strides[-1]
    assert len(set(strides[-100:])) == 1
    assert frame_ms(final, 100.0) <= res.cfg.high * 1000 / 30
    assert frame_ms(final / res.cfg.step, 100.0) > res.cfg.low * 1000 / 30  # one step finer would not fit with room


def test_dynamic_resolution_returns_to_full_when_renderers_join_and_stops_at_its_limits():
    res = Resolution(ResolutionConfig(dynamic=True))
    run(res, full_ms=100.0, renderers=1, fps=30, frames=200)
    assert res.stride > 1.4
    run(res, full_ms=100.0, renderers=8, fps=30, frames=200)  # eight renderers share the work: full resolution
    assert res.stride == 1.0
    run(res, full_ms=5000.0, renderers=1, fps=30, frames=400)  # hopeless: the coarsest it goes, no further
    assert res.stride == res.cfg.max_stride


def test_a_foveation_level_never_goes_finer_than_its_stride_and_keeps_its_inset():
    res = Resolution(ResolutionConfig("medium", dynamic=True))
    radius, stride = LEVELS["medium"]
    run(res, full_ms=1.0, renderers=1, fps=30, frames=100)  # fast renderers: as fine as the level allows
    assert res.stride == stride
    x, y, r, s = res.fovea(640, (300.0, 300.0, 331.5, 300.25))
    assert (x, y, s) == (331.5, 300.25, stride) and r == pytest.approx(radius * 640)


def test_fixed_resolution_ignores_render_times():
    res = Resolution(ResolutionConfig("high"))
    run(res, full_ms=1e4, renderers=1, fps=30, frames=50)
    assert res.stride == LEVELS["high"][1] and res.changes == 0
    assert Resolution(ResolutionConfig()).fovea(640, (1, 1, 320, 240)) == (320.0, 240.0, 0.0, 1.0)


def test_an_unknown_level_is_refused():
    with pytest.raises(ValueError, match="foveation 'ultra'"):
        Resolution(ResolutionConfig("ultra"))


def test_the_scheduler_asks_each_eye_at_the_sessions_stride_and_reuse_and_learns_from_its_answers():
    """Requests name each eye's lens centre and the current stride (and the reuse flag); a renderer slower
    than the interval makes the next requests coarser."""
    views = [View(64, 48, (50.0, 50.0, 30.0, 24.0)), View(64, 48, (50.0, 50.0, 34.0, 24.0))]
    cfg = SchedulerConfig(fps=30.0, resolution=ResolutionConfig("low", dynamic=True))
    s = Scheduler(cfg, views)
    s.add_renderer("r")
    reqs = s.issue(0.0, [np.eye(4)] * 2)
    assert [r.fovea[:2] for _, r in reqs] == [(30.0, 24.0), (34.0, 24.0)]
    assert all(r.flags == p.REUSE and r.fovea[3] == LEVELS["low"][1] for _, r in reqs)
    t = 0.0
    for _ in range(20):
        for _, r in reqs:
            s.complete("r", p.FrameResponse(r.index, r.eye, r.tile, p.OK, bytes(64 * 48 * 3), bytes(64 * 48 * 2),
                                            nerf_ms=80.0, rays=100), t)
        t += 0.1
        reqs = s.issue(t, [np.eye(4)] * 2)
    assert reqs and reqs[0][1].fovea[3] > LEVELS["low"][1]
    fresh = Scheduler(SchedulerConfig(reuse=False), views)
    fresh.add_renderer("r")
    assert [r.flags for _, r in fresh.issue(0.0, [np.eye(4)] * 2)] == [0, 0]  # --no-reuse reaches the renderers
