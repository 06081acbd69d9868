"""Where a scene's glTF assets stand: SCENE/assets.json, part of the scene artifact.

    {"assets": [{"name": "duck", "source": "assets/Duck.glb",
                 "translation": [x, y, z],       XR local-floor metres
                 "rotation": [x, y, z, w],       unit quaternion
                 "scale": s or [sx, sy, sz]}]}

Placements are in XR metres, the headset's units, and reach scene units through the
manifest's scene_from_xr, so an asset keeps its real size whatever the scale of the
reconstruction. A session may move an asset live; the file is the starting layout.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..artifact import ArtifactError, atomic_write_text
from .gltf import compose_trs

FILE = "assets.json"


@dataclass
class Placement:
    name: str
    source: str  # the model file, relative to the scene folder (or absolute)
    translation: tuple = (0.0, 0.0, 0.0)
    rotation: tuple = (0.0, 0.0, 0.0, 1.0)
    scale: float | tuple = 1.0

    def __post_init__(self):
        self.translation = _numbers(self.translation, 3, f"asset {self.name!r}: translation")
        self.rotation = _numbers(self.rotation, 4, f"asset {self.name!r}: rotation")
        s = self.scale if isinstance(self.scale, (list, tuple)) else [self.scale] * 3
        self.scale = _numbers(s, 3, f"asset {self.name!r}: scale")
        if math.sqrt(sum(v * v for v in self.rotation)) < 1e-6:
            raise ArtifactError(f"asset {self.name!r}: rotation quaternion is zero")
        if min(self.scale) <= 0:
            raise ArtifactError(f"asset {self.name!r}: scale must be positive")

    def xr_from_model(self) -> np.ndarray:
        return compose_trs(self.translation, self.rotation, self.scale)

    def path(self, scene: Path) -> Path:
        p = Path(self.source)
        return p if p.is_absolute() else Path(scene) / p


def _numbers(v, n: int, what: str) -> tuple:
    try:
        out = tuple(float(x) for x in v)
    except (TypeError, ValueError) as e:
        raise ArtifactError(f"{what} must be {n} numbers") from e
    if len(out) != n or not all(math.isfinite(x) for x in out):
        raise ArtifactError(f"{what} must be {n} finite numbers, got {list(v)}")
    return out


def read_placements(scene: Path) -> list[Placement]:
    path = Path(scene) / FILE
    if not path.is_file():
        return []
    try:
        items = json.loads(path.read_text())["assets"]
        out = [Placement(**item) for item in items]
    except (OSError, json.JSONDecodeError, KeyError, TypeError) as e:
        raise ArtifactError(f"{path}: not a valid asset list ({e})") from e
    names = [p.name for p in out]
    if len(set(names)) != len(names):
        raise ArtifactError(f"{path}: asset names must be unique")
    return out


def write_placements(scene: Path, placements: list[Placement]) -> None:
    items = [{**asdict(p), "translation": list(p.translation), "rotation": list(p.rotation),
              "scale": list(p.scale)} for p in placements]
    atomic_write_text(Path(scene) / FILE, json.dumps({"assets": items}, indent=1))
