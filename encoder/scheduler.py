"""The frame scheduler: the newest pose becomes frame requests, spread over the renderers.

Pure and clock-free like the reorder buffer. Two modes:

- "frames" (throughput, the paper's): each frame goes whole (every eye) to one renderer,
  the least busy, so N renderers work on N consecutive frames at once;
- "tiles" (latency): each eye is cut into horizontal bands, one per renderer, so all N work
  on the same frame and it is done N times sooner.

Each renderer takes up to `in_flight` requests at once (pipelined: it never idles waiting
for the encoder). A frame that no renderer has room for is not issued at all, rather than
queued behind late work. Completed parts are assembled into one side-by-side RGB frame and its depth.

Nothing waits forever: a frame has a deadline from the moment it is issued (before any latency is
known, `first_frame_s`). A request still unanswered at its frame's deadline is taken back, its frame
given up, and its renderer counted as stalled: it gets no new work until it answers something, and
the requests it still holds for later frames go to the other renderers while those frames can still
make it (a hung GPU thread behind a daemon that still answers pings looks exactly like this). A stalled
renderer holding nothing is given one frame on probation after a backoff (1 s, doubling to 30 s): a
renderer that was only slow for a moment comes back (all of them may have been), a hung one costs one
frame per backoff.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .protocol import OK, REUSE, FrameRequest, FrameResponse
from .resolution import Resolution, ResolutionConfig


@dataclass
class View:
    """One eye's image: its size and intrinsics (pixels)."""

    width: int
    height: int
    intrinsics: tuple  # (fl_x, fl_y, cx, cy)


@dataclass
class SchedulerConfig:
    fps: float = 30.0  # frames issued per second
    mode: str = "frames"  # "frames" (alternate frames over renderers) or "tiles" (split each frame)
    in_flight: int = 4  # requests a renderer may hold at once: two stereo frames, to hide the round trip
    deadline_frames: float = 6.0  # a frame this many intervals later than frames usually take is dropped
    pipeline_below_ms: float = 250.0  # a renderer slower than this per request gets one frame at a time:
    # pipelining hides the round trip, worth a few ms, but doubles the latency of a slow renderer
    first_frame_s: float = 20.0  # what "on time" means before any frame came back (a cold CPU renderer)
    reuse: bool = True  # renderers may reuse their last frame (renderer/reuse.py)
    resolution: ResolutionConfig = field(default_factory=ResolutionConfig)  # foveation, dynamic resolution


@dataclass
class _Frame:
    index: int
    pose_seq: int
    client_ms: float
    issued: float
    parts: set  # (eye, tile) still to come
    rgb: np.ndarray  # [h, sum of widths, 3] side by side
    depth: np.ndarray  # [h, sum of widths] float16 metres along each eye's axis, as the renderers sent it
    requests: dict = field(default_factory=dict)  # (eye, tile) -> its FrameRequest, to reissue it
    render_ms: float = 0.0
    completed: float = 0.0
    work_ms: float = 0.0  # every part's render time, summed
    rays: int = 0  # rays rendered for it
    stride: float = 1.0  # the surround's stride it was asked at


@dataclass
class Scheduler:
    cfg: SchedulerConfig
    views: list[View]
    next_index: int = 0
    issued: int = 0
    not_issued: int = 0  # frames skipped because every renderer was full
    _load: dict[str, set] = field(default_factory=dict)  # renderer -> keys (index, eye, tile) in flight
    _frames: dict[int, _Frame] = field(default_factory=dict)
    _order: list[str] = field(default_factory=list)  # renderers in join order (round-robin tie break)
    _turn: int = 0
    _latencies: list = field(default_factory=list)  # seconds from issue to completion, recent frames
    _render_ms: dict[str, float] = field(default_factory=dict)  # renderer -> moving average of its render time
    _stalled: dict = field(default_factory=dict)  # renderer that missed a deadline -> when it may try again
    _backoff: dict = field(default_factory=dict)  # renderer -> its next probation wait (s), reset by an answer
    now: float = 0.0  # the latest clock the scheduler was given
    reissued: int = 0  # requests moved from a stalled renderer to another
    expired: int = 0  # frames given up at their deadline
    resolution: Resolution | None = None  # from cfg.resolution unless given

    def __post_init__(self):
        if self.resolution is None:
            self.resolution = Resolution(self.cfg.resolution)

    def carry_over(self, old: Scheduler) -> None:
        """A re-shaped stream keeps what it learnt of its renderers' pace (a cold start again would make
        every frame wait `first_frame_s`)."""
        self._latencies, self._render_ms = list(old._latencies), dict(old._render_ms)
        self._stalled, self._backoff = dict(old._stalled), dict(old._backoff)
        self.resolution.stride = max(old.resolution.stride, self.resolution.base_stride)

    @property
    def interval(self) -> float:
        return 1.0 / self.cfg.fps

    def add_renderer(self, rid: str) -> None:
        if rid not in self._load:
            self._load[rid] = set()
            self._order.append(rid)

    def remove_renderer(self, rid: str) -> list[int]:
        """A renderer left: the frames it owed are abandoned. Returns their indices (cancel them downstream)."""
        keys = self._load.pop(rid, set())
        self._render_ms.pop(rid, None)
        self._stalled.pop(rid, None)
        self._backoff.pop(rid, None)
        if rid in self._order:
            self._order.remove(rid)
        lost = sorted({k[0] for k in keys})
        for i in lost:
            self._frames.pop(i, None)
        for other in self._load.values():  # tiles of a lost frame on other renderers are now useless
            other -= {k for k in other if k[0] in lost}
        return lost

    def capacity(self, rid: str) -> int:
        """Requests this renderer may hold: the pipelined cap, or one frame's worth if it is slow; none while
        it is stalled."""
        one_frame = len(self.views)
        if rid in self._stalled:  # on probation: one frame, once its backoff is over and it holds nothing
            return one_frame if self.now >= self._stalled[rid] and not self._load[rid] else 0
        if self._render_ms.get(rid, 0.0) > self.cfg.pipeline_below_ms:
            return one_frame
        return max(self.cfg.in_flight, one_frame)

    def _free(self) -> list[str]:
        """Renderers with room, least busy first, ties in round-robin order."""
        n = len(self._order)
        ranked = [self._order[(self._turn + i) % n] for i in range(n)]
        return sorted((r for r in ranked if len(self._load[r]) < self.capacity(r)), key=lambda r: len(self._load[r]))

    def _tiles(self, view: View, n: int) -> list[tuple]:
        rows = np.linspace(0, view.height, n + 1).round().astype(int)
        return [(0, int(a), view.width, int(b - a)) for a, b in zip(rows[:-1], rows[1:], strict=True) if b > a]

    def issue(self, now: float, eyes_c2w: list[np.ndarray], pose_seq: int = 0, client_ms: float = 0.0,
              scene_time: float = 0.0) -> list[tuple[str, FrameRequest]]:
        """One frame from the newest pose: the requests to send, or [] if no renderer has room."""
        self.now = now
        free = self._free()
        if self.cfg.mode == "tiles":
            parts = [(e, t) for e, v in enumerate(self.views) for t in self._tiles(v, max(len(free), 1))]
            owners = [free[i % len(free)] for i in range(len(parts))] if free else []
        else:
            parts = [(e, (0, 0, v.width, v.height)) for e, v in enumerate(self.views)]
            fits = [r for r in free if len(self._load[r]) + len(parts) <= self.capacity(r)]
            owners = [fits[0]] * len(parts) if fits else []
        if not owners or any(len(self._load[r]) + owners.count(r) > self.capacity(r) for r in set(owners)):
            self.not_issued += 1
            return []
        index = self.next_index
        self.next_index += 1
        self.issued += 1
        self._turn += 1
        h = max(v.height for v in self.views)
        w = sum(v.width for v in self.views)
        rgb, depth = np.zeros((h, w, 3), np.uint8), np.zeros((h, w), np.float16)
        frame = self._frames[index] = _Frame(index, pose_seq, client_ms, now, set(parts), rgb, depth)
        frame.stride = self.resolution.stride
        budget_ms = (self.typical_latency + self.cfg.deadline_frames * self.interval) * 1e3
        out = []
        for (eye, tile), rid in zip(parts, owners, strict=True):
            v = self.views[eye]
            req = FrameRequest(index, eye, tile, v.width, v.height, v.intrinsics,
                               eyes_c2w[min(eye, len(eyes_c2w) - 1)], scene_time, budget_ms, pose_seq,
                               self.resolution.fovea(v.width, v.intrinsics), REUSE if self.cfg.reuse else 0)
            frame.requests[(eye, tile)] = req
            self._load[rid].add((index, eye, tile))
            out.append((rid, req))
        return out

    def expire(self, now: float) -> tuple[list[tuple[str, FrameRequest]], list[int]]:
        """Take back what is overdue. Returns the requests to send again (moved off stalled renderers) and
        the frames given up (cancel them downstream)."""
        self.now = now
        wait = self.typical_latency + self.cfg.deadline_frames * self.interval  # deadline(i) - issued, for all i
        lost = sorted(i for i, f in self._frames.items() if now > f.issued + wait)
        for i in lost:
            self._frames.pop(i)
            for rid, keys in self._load.items():
                if any(k[0] == i for k in keys):
                    backoff = self._backoff.get(rid, 1.0)
                    self._stalled[rid], self._backoff[rid] = now + backoff, min(2 * backoff, 30.0)
                    keys -= {k for k in keys if k[0] == i}
        self.expired += len(lost)
        return self._reissue_from_stalled(), lost

    def _reissue_from_stalled(self) -> list[tuple[str, FrameRequest]]:
        out = []
        for rid in list(self._stalled):
            for key in sorted(self._load.get(rid, ())):
                free = [r for r in self._free() if r not in self._stalled]
                if not free:
                    return out
                self._load[rid].discard(key)
                self._load[free[0]].add(key)
                out.append((free[0], self._frames[key[0]].requests[key[1:]]))
                self.reissued += 1
        return out

    @property
    def typical_latency(self) -> float:
        """The 90th percentile of recent frames' issue-to-answer times: what 'on time' means with N renderers
        pipelined and their jitter; `first_frame_s` until a few frames have come back."""
        return float(np.percentile(self._latencies, 90)) if len(self._latencies) >= 3 else self.cfg.first_frame_s

    def deadline(self, index: int) -> float:
        """When frame `index` stops being worth waiting for: later than usual by deadline_frames intervals."""
        f = self._frames.get(index)
        return (f.issued if f else 0.0) + self.typical_latency + self.cfg.deadline_frames * self.interval

    def complete(self, rid: str, r: FrameResponse, now: float = 0.0) -> _Frame | None:
        """A response arrived; returns the frame once all its parts are in (None otherwise, or if it failed)."""
        key = (r.index, r.eye, tuple(r.tile))
        load = self._load.get(rid)
        self._stalled.pop(rid, None)  # it answered: it is alive, whatever the answer says
        self._backoff.pop(rid, None)
        if load is None or key not in load:
            return None  # not ours (a lost renderer's late answer, or a duplicate)
        load.discard(key)
        if r.status == OK:
            ms = r.gl_ms + r.nerf_ms
            self._render_ms[rid] = ms if rid not in self._render_ms else 0.8 * self._render_ms[rid] + 0.2 * ms
        f = self._frames.get(r.index)
        if f is None:
            return None
        if r.status != OK:
            self._latencies = self._latencies[-31:] + [now - f.issued]  # a drop notice still tells the pace
            self._frames.pop(r.index)
            for other in self._load.values():
                other -= {k for k in other if k[0] == r.index}
            return None
        x0 = sum(v.width for v in self.views[: r.eye])
        x, y, w, h = r.tile
        f.rgb[y : y + h, x0 + x : x0 + x + w] = r.image()
        f.depth[y : y + h, x0 + x : x0 + x + w] = np.frombuffer(r.depth, np.float16).reshape(h, w)
        f.render_ms = max(f.render_ms, r.gl_ms + r.nerf_ms)
        f.work_ms += r.gl_ms + r.nerf_ms
        f.rays += r.rays
        f.parts.discard((r.eye, tuple(r.tile)))
        if f.parts:
            return None
        self._latencies = self._latencies[-31:] + [now - f.issued]
        f.completed = now
        self.resolution.observe(f.work_ms, len(self._order), self.interval)
        return self._frames.pop(r.index)

    def failed(self, index: int) -> bool:
        """True when a frame was issued but will never complete (a part failed or its renderer left)."""
        return index < self.next_index and index not in self._frames

    def in_flight(self, rid: str) -> int:
        return len(self._load.get(rid, ()))

    def stalled(self, rid: str) -> bool:
        return rid in self._stalled
