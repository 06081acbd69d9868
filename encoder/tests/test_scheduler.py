"""The scheduler and the reorder buffer together, driven by simulated renderers on a simulated clock."""

import heapq

import numpy as np
import pytest

from instantxr.encoder.protocol import ERROR, OK, FrameResponse
from instantxr.encoder.reorder import ReorderBuffer
from instantxr.encoder.scheduler import Scheduler, SchedulerConfig, View

VIEWS = [View(64, 48, (50.0, 50.0, 32.0, 24.0)), View(64, 48, (50.0, 50.0, 32.0, 24.0))]
POSE = [np.eye(4), np.eye(4)]


def pattern(eye: int, w: int, h: int) -> np.ndarray:
    """What an honest renderer returns for a whole eye image: unique per eye and pixel."""
    y, x = np.mgrid[0:h, 0:w]
    return np.stack([x * 3 % 256, y * 5 % 256, np.full_like(x, 100 + 50 * eye)], -1).astype(np.uint8)


def answer(req, status=OK) -> FrameResponse:
    x, y, w, h = req.tile
    rgb = np.ascontiguousarray(pattern(req.eye, req.width, req.height)[y : y + h, x : x + w]).tobytes()
    depth = np.zeros(w * h, np.float16).tobytes()
    return FrameResponse(req.index, req.eye, req.tile, status, rgb, depth, pose_seq=req.pose_seq)


@pytest.mark.parametrize("mode", ["frames", "tiles"])
def test_frames_are_assembled_side_by_side(mode):
    s = Scheduler(SchedulerConfig(mode=mode), VIEWS)
    for r in ("a", "b", "c"):
        s.add_renderer(r)
    reqs = s.issue(0.0, POSE, pose_seq=5)
    owners = {rid for rid, _ in reqs}
    assert len(owners) == (3 if mode == "tiles" else 1)
    done = [s.complete(rid, answer(q)) for rid, q in reqs]
    frame = done[-1]
    assert all(d is None for d in done[:-1]) and frame.index == 0 and frame.pose_seq == 5
    expected = np.concatenate([pattern(0, 64, 48), pattern(1, 64, 48)], axis=1)
    np.testing.assert_array_equal(frame.rgb, expected)


def test_frames_mode_spreads_frames_and_respects_in_flight():
    s = Scheduler(SchedulerConfig(mode="frames", in_flight=4), VIEWS)
    for r in ("a", "b"):
        s.add_renderer(r)
    batches = [s.issue(float(i), POSE) for i in range(5)]
    owners = [b[0][0] if b else None for b in batches]
    assert owners[:4].count("a") == 2 and owners[:4].count("b") == 2  # two stereo frames each
    assert owners[4] is None and s.not_issued == 1  # everyone full: the frame is skipped, not queued
    for rid, q in batches[0]:
        s.complete(rid, answer(q))
    assert s.issue(5.0, POSE)  # room again


def test_a_slow_renderer_gets_one_frame_at_a_time():
    s = Scheduler(SchedulerConfig(mode="frames", in_flight=4), VIEWS)
    s.add_renderer("a")
    first = s.issue(0.0, POSE)
    assert s.issue(0.1, POSE)  # pipelined: a second frame before the first is back
    for rid, q in first:
        r = answer(q)
        r.nerf_ms = 4000.0  # it takes seconds per eye
        s.complete(rid, r, 4.0)
    assert s.capacity("a") == 2 and s.in_flight("a") == 2 and s.issue(4.0, POSE) == []


def test_a_lost_renderer_costs_only_its_frames():
    s = Scheduler(SchedulerConfig(mode="tiles"), VIEWS)
    for r in ("a", "b"):
        s.add_renderer(r)
    reqs = s.issue(0.0, POSE)
    lost = s.remove_renderer("b")
    assert lost == [0] and s.failed(0)
    assert all(s.complete(rid, answer(q)) is None for rid, q in reqs)  # late parts are ignored
    reqs = s.issue(1.0, POSE)
    assert {rid for rid, _ in reqs} == {"a"}
    assert [s.complete(rid, answer(q)) for rid, q in reqs][-1].index == 1


def test_an_error_response_fails_the_frame():
    s = Scheduler(SchedulerConfig(mode="frames"), VIEWS)
    s.add_renderer("a")
    (rid, q0), (_, q1) = s.issue(0.0, POSE)
    assert s.complete(rid, answer(q0, ERROR)) is None and s.failed(0)
    assert s.complete(rid, answer(q1)) is None


def simulate(n: int, mode: str, seconds: float = 20.0, seed: int = 0, render_s: float = 0.1,
             kill_at: float | None = None) -> dict:
    """N renderers with lognormal render times on a simulated clock: delivered fps, drops, order."""
    rng = np.random.default_rng(seed)
    cfg = SchedulerConfig(fps=1.0 / render_s * n, mode=mode, in_flight=4)
    s, buf = Scheduler(cfg, VIEWS[:1]), ReorderBuffer()
    for r in range(n):
        s.add_renderer(f"r{r}")
    busy_until = {f"r{r}": 0.0 for r in range(n)}
    events, out, now, tick = [], [], 0.0, 0
    while now < seconds:
        now = tick * s.interval
        tick += 1
        while events and events[0][0] <= now:  # responses due by now, in time order
            t, _, rid, req = heapq.heappop(events)
            if rid in busy_until:
                frame = s.complete(rid, answer(req), t)
                if frame is not None:
                    out += [i for i, _ in buf.push(frame.index, frame, t)]
        if kill_at is not None and now >= kill_at and "r0" in busy_until:
            del busy_until["r0"]
            for i in s.remove_renderer("r0"):
                buf.cancel(i)
            kill_at = None
        for rid, req in s.issue(now, POSE):
            if req.eye == 0 and req.tile[1] == 0:  # once per frame
                buf.expect(req.index, s.deadline(req.index))
            cost = render_s * (req.tile[3] / VIEWS[0].height) * rng.lognormal(0.0, 0.25) / np.exp(0.25**2 / 2)
            start = max(now, busy_until[rid])
            busy_until[rid] = start + cost  # one request at a time per renderer, the rest queue on it
            heapq.heappush(events, (start + cost, id(req), rid, req))
        out += [i for i, _ in buf.poll(now)]
    return {"fps": len(out) / seconds, "violations": sum(a >= b for a, b in zip(out, out[1:], strict=False)),
            "skipped": buf.stats.skipped, "late": buf.stats.late, "not_issued": s.not_issued}


@pytest.mark.parametrize("n", [1, 2, 4, 8, 16])
def test_simulated_throughput_and_order(n):
    r = simulate(n, "frames")
    assert r["violations"] == 0
    assert r["fps"] >= 0.9 * n * 10.0, r  # one renderer makes 10 frames/s


def test_simulated_tiles_mode():
    r = simulate(4, "tiles")
    assert r["violations"] == 0 and r["fps"] >= 0.9 * 4 * 10.0, r


def test_simulated_renderer_death_keeps_order():
    r = simulate(4, "frames", kill_at=5.0)  # 5 s with 4 renderers, then 15 s with 3
    assert r["violations"] == 0 and r["fps"] >= 0.9 * (5 * 40 + 15 * 30) / 20, r


def test_renderers_that_all_missed_a_deadline_come_back_on_probation():
    """A stalled renderer gets no work until it answers; one holding nothing could never answer again, so
    after a backoff it gets one frame on probation. Before that, a moment of load that made every renderer
    miss a deadline stopped the stream for good (seen in the browser tests on a busy machine)."""
    s = Scheduler(SchedulerConfig(fps=30.0, first_frame_s=0.5), VIEWS)
    for r in ("a", "b"):
        s.add_renderer(r)
    sent = s.issue(0.0, POSE) + s.issue(0.0, POSE)
    assert {rid for rid, _ in sent} == {"a", "b"}
    _, lost = s.expire(1.0)  # both frames are late: both renderers stalled
    assert lost == [0, 1] and s.stalled("a") and s.stalled("b")
    assert s.issue(1.5, POSE) == [], "no work inside the backoff"
    probe = s.issue(2.1, POSE)  # 1 s after the stall: one frame each on probation, and no more
    (rid,) = {r for r, _ in probe}
    (other,) = {r for r, _ in s.issue(2.1, POSE)} - {rid}
    assert s.issue(2.1, POSE) == []
    for _, q in probe:
        s.complete(rid, answer(q), 2.2)
    assert not s.stalled(rid) and len(s.issue(2.3, POSE)) == 2, "it answered: back to full work"


def test_a_renderer_that_never_answers_is_tried_less_and_less_often():
    s = Scheduler(SchedulerConfig(fps=30.0, first_frame_s=0.5), VIEWS)
    s.add_renderer("hung")
    tries, t = [], 0.0
    while t < 120.0:
        if s.issue(t, POSE):
            tries.append(t)
        s.expire(t)
        t += 0.05
    gaps = np.diff(tries)
    assert len(tries) < 12 and gaps[-1] >= 29.0 and all(b >= a for a, b in zip(gaps, gaps[1:], strict=False))
