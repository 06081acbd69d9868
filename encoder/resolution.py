"""How much of each frame is rendered at full resolution: foveation levels and dynamic resolution. Pure.

Foveation (renderer/foveation.py): each eye's request names its foveal centre, the lens centre (the projection's
principal point, which is where the headset's optics put the sharpest pixels), an inset radius and the
surround's stride. Fixed levels, as a headset's fixed foveated rendering offers them, trade the periphery's
resolution for render time; the radius is a fraction of the eye's width.

Dynamic resolution: the session holds its frame rate by moving the surround's stride (the whole image's, with
foveation off) between the level's stride and `max_stride`, from the render times the renderers report. A frame's
work (every part's render time summed) spread over the renderers must fit in one frame interval; above
`high` of it the stride grows, below `low` of it it shrinks back, one step per `settle` frames, so a single
slow frame or the change's own effect does not make it swing. The client draws every frame at the display size
whatever the stride: only the renderers' work changes.
"""

from __future__ import annotations

from dataclasses import dataclass

LEVELS = {  # name -> (inset radius as a fraction of the eye's width, surround stride)
    "off": (0.0, 1.0),
    "low": (0.45, 1.5),
    "medium": (0.35, 2.0),
    "high": (0.25, 3.0),
}
MAX_STRIDE = 4.0  # the coarsest dynamic resolution goes (the protocol allows up to 8)


@dataclass
class ResolutionConfig:
    foveation: str = "off"  # a LEVELS name
    dynamic: bool = False  # move the stride to hold the frame rate
    max_stride: float = MAX_STRIDE
    high: float = 0.9  # of the frame interval: slower than this, coarser
    low: float = 0.55  # faster than this, finer
    step: float = 1.2  # stride factor per change
    settle: int = 4  # frames observed between changes


@dataclass
class Resolution:
    cfg: ResolutionConfig
    stride: float = 1.0
    _seen: int = 0
    _ms: float | None = None  # moving average of a frame's work per renderer
    changes: int = 0

    def __post_init__(self):
        if self.cfg.foveation not in LEVELS:
            raise ValueError(f"foveation {self.cfg.foveation!r}: expected one of {', '.join(LEVELS)}")
        self.stride = self.base_stride

    @property
    def base_stride(self) -> float:
        return LEVELS[self.cfg.foveation][1]

    def fovea(self, width: int, intrinsics: tuple) -> tuple:
        """(x, y, radius, stride) of one eye's request: the inset around the lens centre."""
        radius = LEVELS[self.cfg.foveation][0] * width
        return (float(intrinsics[2]), float(intrinsics[3]), radius, float(self.stride))

    def observe(self, work_ms: float, renderers: int, interval_s: float) -> None:
        """A frame came back: work_ms is its parts' render times summed."""
        if not self.cfg.dynamic or renderers <= 0:
            return
        per = work_ms / renderers
        self._ms = per if self._ms is None else 0.7 * self._ms + 0.3 * per
        self._seen += 1
        if self._seen < self.cfg.settle:
            return
        budget = interval_s * 1e3
        old = self.stride
        if self._ms > self.cfg.high * budget:
            self.stride = min(self.stride * self.cfg.step, self.cfg.max_stride)
        elif self._ms < self.cfg.low * budget:
            self.stride = max(self.stride / self.cfg.step, self.base_stride)
        if self.stride != old:
            self._seen, self._ms = 0, None  # judge the new stride by its own frames
            self.changes += 1
