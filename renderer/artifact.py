"""The scene artifact: the folder a reconstructed and trained scene lives in.

Contract (format version 1), shared by reconstruct, train, render and the operator:

    SCENE/
      scene.json       manifest: {"format": "instantxr.scene", "version": 1,
                        "aabb": [[xmin,ymin,zmin],[xmax,ymax,zmax]]   scene units,
                        "scene_from_xr": 4x4 row-major, XR "local-floor" metres -> scene units,
                        "up": [x,y,z] scene up direction,
                        "inputs_sha256": hash of the photos and options that made it,
                        "source": "sfm" | "given-poses",
                        "unbounded": whether the photos see past the box (space beyond it is
                        contracted, nerf/space.py), "registered": n, ...}
      transforms.json  poses, instant-ngp convention: fl_x fl_y cx cy w h, frames[] of
                        {file_path (relative to SCENE), transform_matrix (camera-to-world,
                        OpenGL axes), split: "train" | "val" | "test"}; a frame whose camera
                        differs (mixed sizes, portrait and landscape) carries its own
                        fl_x fl_y cx cy w h, as nerfstudio writes them
      images/          the photos the poses refer to (undistorted pinhole, resized)
      model.pt         trained field (see nerf/checkpoint.py), absent until trained
      metrics.json     training metrics, absent until trained
      assets.json      optional: glTF assets and where they stand, in XR metres (assets/placement.py)
      assets/          optional: the model files assets.json refers to

A reader refuses a version it does not know; every pose is checked to be a finite
rigid transform, so a bad transforms.json is rejected before anything is written.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .camera import Intrinsics

FORMAT = "instantxr.scene"
FORMAT_VERSION = 1
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
MAX_SIDE = 1 << 15  # pixels: a camera larger than this is a typo or an attack, never a photo


class ArtifactError(ValueError):
    """Input or artifact that cannot be used; the message says what and where."""


@dataclass
class Frame:
    file_path: str  # relative to the folder of the transforms.json
    c2w: np.ndarray  # [4, 4] camera-to-world, OpenGL axes
    split: str = "train"
    k: Intrinsics | None = None  # this photo's own camera; None: the set's shared one


@dataclass
class Poses:
    intrinsics: Intrinsics  # the shared camera (the first frame's when every frame has its own)
    frames: list[Frame]

    def split(self, name: str) -> list[Frame]:
        return [f for f in self.frames if f.split == name]

    def camera(self, f: Frame) -> Intrinsics:
        return f.k or self.intrinsics


@dataclass
class Manifest:
    aabb: np.ndarray  # [2, 3] scene units
    scene_from_xr: np.ndarray = field(default_factory=lambda: np.eye(4))
    up: tuple = (0.0, 1.0, 0.0)
    inputs_sha256: str = ""
    source: str = "given-poses"
    unbounded: bool = False  # the photos see past the box (a real place): the field contracts space beyond it
    extra: dict = field(default_factory=dict)

    @property
    def metres_to_scene(self) -> float:
        """Scale from XR metres to scene units (the transform is a similarity)."""
        return float(np.cbrt(abs(np.linalg.det(self.scene_from_xr[:3, :3]))))


def check_rigid(m, where: str) -> np.ndarray:
    """A finite 4x4 rigid transform (rotation + translation), or ArtifactError."""
    try:
        m = np.asarray(m, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ArtifactError(f"{where}: transform_matrix is not a numeric 4x4 matrix") from e
    if m.shape == (3, 4):
        m = np.vstack([m, [0, 0, 0, 1]])
    if m.shape != (4, 4):
        raise ArtifactError(f"{where}: transform_matrix has shape {m.shape}, expected 4x4")
    if not np.all(np.isfinite(m)):
        raise ArtifactError(f"{where}: transform_matrix contains NaN or inf")
    if not np.allclose(m[3], [0, 0, 0, 1], atol=1e-6):
        raise ArtifactError(f"{where}: transform_matrix last row is {m[3].tolist()}, expected [0, 0, 0, 1]")
    r = m[:3, :3]
    if not np.allclose(r.T @ r, np.eye(3), atol=1e-3) or np.linalg.det(r) < 0:
        raise ArtifactError(f"{where}: transform_matrix is not rigid (rotation part is not orthonormal)")
    return m


class MissingImage(ArtifactError):
    """A frame names a photo that is not there (instant-ngp's own captures list more frames than they ship)."""


def resolve_image(folder: Path, file_path: str) -> Path:
    """The photo a frame names, inside `folder` (never outside it: a `../` or absolute file_path would copy
    any file the process can read into the artifact). NeRF-synthetic writes it without a suffix ("./train/r_0")."""
    if not isinstance(file_path, str) or not file_path:
        raise ArtifactError(f"{folder}: a frame's file_path is not a path")
    p = folder / file_path
    root = folder.resolve()
    outside = ArtifactError(f"{folder}: file_path {file_path!r} points outside the photo set")
    if root not in p.resolve().parents:  # checked before looking: an outside path is an error, never "missing"
        raise outside
    for c in (p, *(p.with_name(p.name + s) for s in IMAGE_SUFFIXES)):
        if c.suffix.lower() in IMAGE_SUFFIXES and c.is_file():
            if root not in c.resolve().parents:  # a link inside that points out
                raise outside
            return c
    raise MissingImage(f"{folder / file_path}: image not found")


CAMERA_KEYS = ("fl_x", "fl_y", "cx", "cy", "w", "h", "camera_angle_x")


def _intrinsics(meta: dict, where, image_size) -> Intrinsics:
    try:
        return _checked_intrinsics(meta, where, image_size)
    except ArtifactError:
        raise
    except (TypeError, ValueError, OverflowError):
        raise ArtifactError(f"{where}: intrinsics are not numbers") from None


def _checked_intrinsics(meta: dict, where, image_size) -> Intrinsics:
    w, h = meta.get("w"), meta.get("h")
    if w is None or h is None:
        w, h = image_size()
    w, h = int(w), int(h)
    if "fl_x" in meta:
        fx = float(meta["fl_x"])
        fy = float(meta.get("fl_y", fx))
    elif "camera_angle_x" in meta:
        angle = float(meta["camera_angle_x"])
        if not 0 < angle < math.pi:
            raise ArtifactError(f"{where}: camera_angle_x {angle} is not between 0 and pi")
        fx = fy = 0.5 * w / math.tan(0.5 * angle)
    else:
        raise ArtifactError(f"{where}: no focal length (fl_x or camera_angle_x)")
    k = Intrinsics(fx, fy, float(meta.get("cx", w / 2)), float(meta.get("cy", h / 2)), w, h)
    finite = all(math.isfinite(v) for v in (k.fl_x, k.fl_y, k.cx, k.cy))
    if not finite or min(k.fl_x, k.fl_y) <= 0 or not (0 < k.w <= MAX_SIDE and 0 < k.h <= MAX_SIDE) \
            or not (-k.w <= k.cx <= 2 * k.w and -k.h <= k.cy <= 2 * k.h):
        raise ArtifactError(f"{where}: invalid intrinsics {k}")
    return k


def frame_camera(shared: dict, frame: dict) -> dict:
    """A frame's camera keys over the file's: a frame of its own size centres its principal point unless it
    gives one, and a frame's own field of view stands over the file's focal length."""
    out = dict(shared)
    if "w" in frame or "h" in frame:
        out.pop("cx", None), out.pop("cy", None)
    if "camera_angle_x" in frame:
        out.pop("fl_x", None), out.pop("fl_y", None)
    return {**out, **{c: frame[c] for c in CAMERA_KEYS if c in frame}}


def read_transforms(path: Path, split: str | None = None) -> Poses:
    """Read one transforms file (instant-ngp or NeRF-synthetic style), validated."""
    path = Path(path)
    try:
        meta = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ArtifactError(f"{path}: cannot read transforms ({e})") from e
    frames_meta = meta.get("frames")
    if not isinstance(frames_meta, list) or not frames_meta:
        raise ArtifactError(f"{path}: no frames")

    def image_size(*frames):
        from PIL import Image

        for f in frames:
            try:
                with Image.open(resolve_image(path.parent, f.get("file_path") if isinstance(f, dict) else None)) as im:
                    return im.size
            except MissingImage:
                continue
            except (OSError, ValueError, Image.DecompressionBombError) as e:
                raise ArtifactError(f"{path}: {f.get('file_path')}: not a readable image ({e})") from None
        raise ArtifactError(f"{path}: no w and h given, and no photo to read them from")

    shared_keys = {c: meta[c] for c in CAMERA_KEYS if c in meta}
    shared = None
    if {"fl_x", "camera_angle_x"} & set(meta):
        shared = _intrinsics(meta, path, lambda: image_size(*frames_meta))
    frames = []
    for i, f in enumerate(frames_meta):
        where = f"{path} frame {i}"
        if not isinstance(f, dict) or "file_path" not in f or "transform_matrix" not in f:
            raise ArtifactError(f"{where}: needs file_path and transform_matrix")
        own = None
        if any(c in f for c in CAMERA_KEYS):  # nerfstudio: a frame may carry its own camera
            own = _intrinsics(frame_camera(shared_keys, f), where, lambda f=f: image_size(f))
        elif shared is None:
            raise ArtifactError(f"{where}: no focal length (fl_x or camera_angle_x), in the frame or the file")
        frames.append(Frame(str(f["file_path"]), check_rigid(f["transform_matrix"], where),
                            split or f.get("split", "train"), None if own == shared else own))
    return Poses(shared or frames[0].k, frames)


def write_transforms(path: Path, poses: Poses, **extra) -> None:
    meta = {**poses.intrinsics.as_dict(), **extra}
    meta["camera_angle_x"] = 2 * math.atan(0.5 * poses.intrinsics.w / poses.intrinsics.fl_x)
    meta["frames"] = [
        {"file_path": f.file_path, "transform_matrix": f.c2w.tolist(), "split": f.split,
         **(f.k.as_dict() if f.k and f.k != poses.intrinsics else {})} for f in poses.frames
    ]
    atomic_write_text(path, json.dumps(meta, indent=1))


def read_manifest(scene: Path) -> Manifest:
    path = Path(scene) / "scene.json"
    try:
        meta = json.loads(path.read_text())
    except FileNotFoundError as e:
        raise ArtifactError(f"{scene}: not a scene artifact (no scene.json); run `instantxr reconstruct`") from e
    except (OSError, json.JSONDecodeError) as e:
        raise ArtifactError(f"{path}: unreadable ({e})") from e
    if meta.get("format") != FORMAT:
        raise ArtifactError(f"{path}: not an InstantXR scene (format {meta.get('format')!r})")
    if meta.get("version") != FORMAT_VERSION:
        raise ArtifactError(
            f"{path}: scene format version {meta.get('version')!r} is not supported "
            f"(this build reads version {FORMAT_VERSION})"
        )
    aabb = np.asarray(meta["aabb"], dtype=np.float64)
    if aabb.shape != (2, 3) or not np.all(np.isfinite(aabb)) or np.any(aabb[1] <= aabb[0]):
        raise ArtifactError(f"{path}: invalid aabb {meta['aabb']}")
    known = {"format", "version", "aabb", "scene_from_xr", "up", "inputs_sha256", "source", "unbounded"}
    if not isinstance(meta.get("unbounded", False), bool):
        raise ArtifactError(f"{path}: unbounded must be true or false, not {meta['unbounded']!r}")
    return Manifest(
        aabb=aabb,
        scene_from_xr=np.asarray(meta.get("scene_from_xr", np.eye(4).tolist()), dtype=np.float64),
        up=tuple(meta.get("up", (0, 1, 0))),
        inputs_sha256=meta.get("inputs_sha256", ""),
        source=meta.get("source", "given-poses"),
        unbounded=meta.get("unbounded", False),
        extra={k: v for k, v in meta.items() if k not in known},
    )


def write_manifest(scene: Path, m: Manifest) -> None:
    meta = {
        "format": FORMAT,
        "version": FORMAT_VERSION,
        "aabb": np.asarray(m.aabb).tolist(),
        "scene_from_xr": np.asarray(m.scene_from_xr).tolist(),
        "up": list(m.up),
        "inputs_sha256": m.inputs_sha256,
        "source": m.source,
        "unbounded": m.unbounded,
        **m.extra,
    }
    atomic_write_text(Path(scene) / "scene.json", json.dumps(meta, indent=1))


def atomic_write_text(path: Path, text: str) -> None:
    """Write via a temporary file and rename, so a crash never leaves half a file."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, path)


def sha256_files(paths, extra: str = "") -> str:
    """Hash of file names and contents (and options), order-independent."""
    h = hashlib.sha256(extra.encode())
    for p in sorted(Path(p) for p in paths):
        h.update(p.name.encode())
        with open(p, "rb") as f:  # in pieces: a video may be gigabytes
            h.update(hashlib.file_digest(f, "sha256").digest())
    return h.hexdigest()
