"""Photos (or a video's stills) -> posed photos: the scene artifact's poses, by SfM or from poses already given.

A photo set with poses (transforms.json, or NeRF-synthetic transforms_{train,val,test}.json)
skips SfM. Otherwise pycolmap runs SIFT extraction and matching (features.py), incremental mapping
and, when that leaves photos out, global mapping (GLOMAP); the model
registering more photos is kept, undistorted to pinhole (and kept in sparse/ for COLMAP), and the
scene is normalised: rotated so the mean camera up is +y, centred, and boxed around the points.

Everything is built in a temporary folder beside OUT and moved in at the end, so a
failure leaves OUT as it was.
"""

from __future__ import annotations

import json
import math
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import ExifTags, Image, ImageOps, UnidentifiedImageError

from .alignment import align, rotation_to
from .artifact import (
    IMAGE_SUFFIXES,
    MAX_SIDE,
    ArtifactError,
    Frame,
    Manifest,
    MissingImage,
    Poses,
    check_rigid,
    read_manifest,
    read_transforms,
    resolve_image,
    sha256_files,
    write_manifest,
    write_transforms,
)
from .camera import Intrinsics, fitted_size
from .clip import VIDEO_SUFFIXES, is_clip, write_stills
from .features import extract, match, why_not_registered
from .lens import Undistorter, distortion
from .posed_points import place_on_floor, triangulate

MIN_IMAGES = 3
PAST_BOX = 0.01  # an SfM scene with more of its points far past its box than this is unbounded
UNREADABLE = (OSError, UnidentifiedImageError, Image.DecompressionBombError, ValueError)  # what PIL raises


@dataclass
class ReconstructOptions:
    max_side: int = 800  # longest image side in the artifact
    force_sfm: bool = False  # run SfM even when the photo set carries poses
    min_registered_fraction: float = 0.5  # fewer registered photos than this is an error
    test_every: int = 8  # every n-th registered photo is held out for evaluation (SfM scenes)
    max_features: int = 4096
    mapper: str = "auto"  # incremental, then global when photos are left out; or only one of them
    camera_height: float | None = None  # metres above the floor the photos were taken from (SfM scale)
    stills: int = 100  # from a video: the sharpest frame of each of this many equal stretches
    unbounded: bool | None = None  # contract space past the box (nerf/space.py); None: decided from the photos
    matching: str = "auto"  # exhaustive, sequential or retrieval; auto: by the set's size and kind (match())


def log(msg: str) -> None:
    print(msg, flush=True)


# -- photo sets -------------------------------------------------------------------
def list_photos(folder: Path) -> list[Path]:
    """The photos of a folder (images/ inside it if present), checked to decode (sizes may differ: each size
    and EXIF camera model gets its own camera)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ArtifactError(f"{folder}: not a folder of photos, nor a video ({', '.join(VIDEO_SUFFIXES)})")
    root = folder / "images" if (folder / "images").is_dir() else folder
    photos = sorted(p for p in root.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())
    others = [p.name for p in root.iterdir() if p.is_file() and p not in photos]
    if not photos:
        hint = f" (found only {', '.join(others[:5])})" if others else ""
        raise ArtifactError(f"{root}: no photos (.png, .jpg){hint}")
    if len(photos) < MIN_IMAGES:
        raise ArtifactError(f"{root}: {len(photos)} photo(s); structure from motion needs at least {MIN_IMAGES}")
    looks = []
    for p in photos:
        try:
            with Image.open(p) as im:
                im.load()  # decodes the whole file: a truncated JPEG fails here, not in SfM
                looks.append(np.asarray(ImageOps.exif_transpose(im).convert("L").resize((64, 64)), np.float32))
        except UNREADABLE as e:
            raise ArtifactError(f"{p}: not a readable image ({e})") from None
    return distinct(photos, looks, root)


SAME_PICTURE = 2.0  # mean absolute difference (of 255) of 64x64 thumbnails below which photos are one picture


def distinct(photos: list[Path], looks: list[np.ndarray], root: Path) -> list[Path]:
    """The photos less copies of one picture (a copy adds no view and no baseline to triangulate from)."""
    kept, copies = [], []  # kept: photos whose thumbnails fill thumbs[:len(kept)]
    thumbs = np.empty((len(photos), *looks[0].shape), np.float32)
    for p, a in zip(photos, looks, strict=True):
        diff = np.abs(thumbs[: len(kept)] - a).mean((1, 2))
        if diff.size and diff.min() < SAME_PICTURE:
            copies.append((p, kept[int(diff.argmin())]))
        else:
            thumbs[len(kept)] = a
            kept.append(p)
    if copies:
        pairs = [f"{p.name} = {q.name}" for p, q in copies]
        if len(kept) < MIN_IMAGES:
            raise ArtifactError(f"{root}: {len(photos)} photos but {len(kept)} distinct picture(s) ({_names(pairs)});"
                                f" structure from motion needs at least {MIN_IMAGES} views from different places")
        log(f"warning: {len(copies)} photo(s) are copies of another and are left out: {_names(pairs)}")
    return kept


def upright_size(im: Image.Image) -> tuple[int, int]:
    """Width and height as shown: EXIF orientations 5-8 turn the stored image by 90 degrees."""
    return im.size[::-1] if im.getexif().get(0x0112, 1) in (5, 6, 7, 8) else im.size


def camera_key(path: Path, size: tuple[int, int]) -> tuple:
    """What tells two photos' cameras apart: the size SfM sees and EXIF's make, model and focal length."""
    with Image.open(path) as im:
        exif = im.getexif()
        focal = exif.get_ifd(0x8769).get(0x920A, "")
    return size, str(exif.get(0x010F, "")).strip(), str(exif.get(0x0110, "")).strip(), str(focal)


def exif_focal_px(path: Path, w: int, h: int) -> float | None:
    """Focal length in pixels from EXIF (35 mm equivalent), or None."""
    with Image.open(path) as im:
        sub = im.getexif().get_ifd(0x8769)
    tags = {ExifTags.TAGS.get(k, k): v for k, v in sub.items()}
    f35 = tags.get("FocalLengthIn35mmFilm")
    if f35:
        return float(f35) / 36.0 * max(w, h)
    return None


def photo_size(path: Path) -> tuple[int, int]:
    """Width and height as shown, from the header alone."""
    try:
        with Image.open(path) as im:
            return upright_size(im)
    except UNREADABLE as e:
        raise ArtifactError(f"{path}: not a readable image ({e})") from None


def resize_into(src: Path, dst: Path, max_side: int, lens: Undistorter | None = None,
                upright: bool = True) -> tuple[int, int]:
    """Copy a photo, scaled down to max_side, turned upright by its EXIF orientation (COLMAP models were made
    from the photos as stored: `upright=False`) and, given a lens, undistorted (one decode, one encode);
    returns the copy's size."""
    try:
        return _resize_into(src, dst, max_side, lens, upright)
    except UNREADABLE as e:
        raise ArtifactError(f"{src}: not a readable image ({e})") from None


def _resize_into(src: Path, dst: Path, max_side: int, lens: Undistorter | None, upright: bool) -> tuple[int, int]:
    with Image.open(src) as im:
        im.load()
        if upright:
            im = ImageOps.exif_transpose(im)  # as a viewer shows it (phones store portraits turned)
        if fitted_size(im.size, max_side) != im.size:
            im = im.resize(fitted_size(im.size, max_side), Image.Resampling.LANCZOS)
        if lens is not None:
            im = Image.fromarray(lens(np.asarray(im.convert("RGB"))))
        dst.parent.mkdir(parents=True, exist_ok=True)
        if dst.suffix.lower() in (".jpg", ".jpeg"):
            im.convert("RGB").save(dst, quality=95)
        else:
            im.save(dst)
        return im.size


def pose_source(folder: Path) -> tuple[str, list[Path]] | None:
    """How a photo set gives its poses ("transforms", "colmap", "llff") and the files that say so, or None."""
    folder = Path(folder)
    if not folder.is_dir():
        return None
    if files := given_pose_files(folder):
        return "transforms", [p for p, _ in files]
    if model := colmap_model(folder):
        return "colmap", sorted(p for p in model.iterdir() if p.is_file())
    if (folder / "poses_bounds.npy").is_file():
        return "llff", [folder / "poses_bounds.npy"]
    return None


def colmap_model(folder: Path) -> Path | None:
    """A COLMAP project's model, sparse/0 or sparse/ (binary or text), if the folder has one."""
    for d in (folder / "sparse" / "0", folder / "sparse"):
        if any((d / f"images{e}").is_file() for e in (".bin", ".txt")):
            return d
    return None


def given_pose_files(folder: Path) -> list[tuple[Path, str | None]]:
    folder = Path(folder)
    if (folder / "transforms.json").is_file():
        return [(folder / "transforms.json", None)]
    split_files = [(folder / f"transforms_{s}.json", s) for s in ("train", "val", "test")]
    return [(p, s) for p, s in split_files if p.is_file()]


# -- normalisation ----------------------------------------------------------------
def focus_box(c2ws: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """Box of an outside-in capture: around the point nearest all optical axes, `scale` times the object's."""
    o, d = c2ws[:, :3, 3], -c2ws[:, :3, 2]
    a = sum(np.eye(3) - np.outer(di, di) for di in d)
    b = sum((np.eye(3) - np.outer(di, di)) @ oi for oi, di in zip(o, d, strict=True))
    centre = np.linalg.lstsq(a, b, rcond=None)[0]
    half = 0.375 * scale * float(np.median(np.linalg.norm(o - centre, axis=1)))
    return np.stack([centre - half, centre + half])


def normalise_sfm(c2ws: np.ndarray, points: np.ndarray):
    """Rotate mean camera up to +y, centre on the points, box them. -> (c2ws', aabb, world_from_sfm)"""
    up = c2ws[:, :3, 1].mean(0)
    rot = rotation_to(up, np.array([0.0, 1.0, 0.0]))
    pts = points @ rot.T
    cams = c2ws[:, :3, 3] @ rot.T
    lo, hi = np.percentile(pts, 2, axis=0), np.percentile(pts, 98, axis=0)
    lo, hi = np.minimum(lo, cams.min(0)), np.maximum(hi, cams.max(0))
    centre = (lo + hi) / 2
    scale = 4.0 / float(np.max(hi - lo))  # the longest side of the box becomes 4 units (SfM scale is arbitrary)
    m = np.eye(4)
    m[:3, :3] = scale * rot
    m[:3, 3] = -scale * centre
    out = c2ws.copy()
    out[:, :3, :3] = rot @ c2ws[:, :3, :3]
    out[:, :3, 3] = (cams - centre) * scale
    margin = 0.05 * (hi - lo) * scale
    aabb = np.stack([(lo - centre) * scale - margin, (hi - centre) * scale + margin])
    return out, aabb, m


# -- the two paths ----------------------------------------------------------------
def _names(names: list[str], n: int = 5) -> str:
    return ", ".join(names[:n]) + (f" and {len(names) - n} more" if len(names) > n else "")


def import_poses(folder: Path, work: Path, opts: ReconstructOptions) -> Manifest:
    """Given poses: the photos copied (scaled, undistorted), each with its own camera where the set gives one
    per frame, frames whose photo is missing skipped and named, and a test split held out when the set has none
    (a single transforms.json)."""
    files = given_pose_files(folder)
    found, meta0, aabb, missing = [], None, None, []  # found: (photo, its frame, its camera, its file's meta)
    for path, split in files:
        poses = read_transforms(path, split)
        meta = json.loads(path.read_text())
        meta0 = meta0 or meta
        if "aabb" in meta:
            aabb = np.asarray(meta["aabb"], dtype=np.float64)
        for f, f_meta in zip(poses.frames, meta["frames"], strict=True):
            try:
                src = resolve_image(path.parent, f.file_path)
            except MissingImage:
                missing.append(f.file_path)
                continue
            rel = f"images/{f.split}/{src.name}" if split else f"images/{src.name}"
            found.append((src, Frame(rel, f.c2w, f.split), poses.camera(f), ({**meta, **f_meta}, path)))
    if missing:
        log(f"warning: {len(missing)} of {len(missing) + len(found)} frames have no photo and are skipped: "
            f"{_names(missing)}")
    if len(found) < MIN_IMAGES:
        raise ArtifactError(f"{folder}: {len(found)} posed photo(s) found; at least {MIN_IMAGES} are needed")
    lenses: dict[tuple, Undistorter] = {}
    frames = []
    for src, f, k, (meta, where) in found:
        k = photo_camera(k, photo_size(src), opts.max_side, src)
        lens = lens_for(k, meta, where, lenses)
        resize_into(src, work / f.file_path, opts.max_side, lens)
        frames.append(Frame(f.file_path, f.c2w, f.split, lens.intrinsics if lens else k))
    if all(f.split == "train" for f in frames):  # nothing held out: every n-th photo is, as for SfM scenes
        frames = [Frame(f.file_path, f.c2w, "test" if i % opts.test_every == opts.test_every - 1 else "train", f.k)
                  for i, f in enumerate(frames)]
        log(f"no test split given: every {opts.test_every}th photo held out "
            f"({sum(f.split == 'test' for f in frames)} of {len(frames)})")
    train = np.stack([f.c2w for f in frames if f.split == "train"])
    unbounded = given_unbounded(aabb is not None, meta0, found[0][0], opts)
    if aabb is None and unbounded:
        aabb = around_cameras(focus_box(train), train)
    elif aabb is None:
        aabb = focus_box(train, aabb_scale(meta0, files[0][0]))
    write_transforms(work / "transforms.json", shared_camera(frames))
    log(f"poses given for {len(frames)} photos: structure from motion skipped"
        + ("; space past the cameras is contracted (unbounded scene)" if unbounded else ""))
    return Manifest(aabb=aabb, source="given-poses", unbounded=unbounded,
                    extra={"registered": len(frames), "photos": len(frames) + len(missing), "missing": missing})


def given_unbounded(box_given: bool, meta: dict, photo: Path, opts: ReconstructOptions) -> bool:
    """Whether a posed set sees past its box: as asked; never when it names its box or instant-ngp's
    aabb_scale sizes one (instant-ngp marches that box and nothing past it: fox, in its aabb_scale-4 box,
    reaches 24.7 dB at 1500 steps against 23.5 contracted); else unless its photos have alpha (an object on
    nothing, as NeRF's synthetic sets are). A real capture sees a room, a street, sky."""
    if opts.unbounded is not None:
        return opts.unbounded
    if box_given or "aabb_scale" in meta:
        return False
    with Image.open(photo) as im:
        return "A" not in im.getbands()


def around_cameras(box: np.ndarray, c2ws: np.ndarray) -> np.ndarray:
    """The box of an unbounded scene: its focus box and every camera (space past it is contracted, so what
    the cameras stand among keeps the finest cells, as nerfstudio scales an unbounded capture's cameras into
    its box)."""
    o = c2ws[:, :3, 3]
    lo, hi = np.minimum(box[0], o.min(0)), np.maximum(box[1], o.max(0))
    margin = 0.05 * (hi - lo)
    return np.stack([lo - margin, hi + margin])


def photo_camera(k: Intrinsics, size: tuple[int, int], max_side: int, src: Path) -> Intrinsics:
    """A frame's camera at the size its photo is copied at; a photo whose shape is not its camera's is an error
    (its pixels would be placed wrongly)."""
    if abs(size[0] * k.h - size[1] * k.w) > 0.01 * k.w * k.h:
        raise ArtifactError(f"{src}: the photo is {size[0]}x{size[1]} but its camera is {k.w}x{k.h}; "
                            "each photo needs the camera it was taken with (fl_x, w, h for that frame)")
    return k.scaled(*fitted_size(size, max_side))


def lens_for(k: Intrinsics, meta: dict, where: Path, lenses: dict) -> Undistorter | None:
    """The undistorter of a frame's camera and its distortion (shared by every frame with the same ones)."""
    coeffs = distortion(meta, where)
    if not coeffs:
        return None
    key = (k, tuple(sorted(coeffs.items())), meta.get("camera_model"))
    if key not in lenses:
        lenses[key] = lens = Undistorter(k, coeffs, meta.get("camera_model"), where)
        log(f"lens distortion removed ({', '.join(f'{n} {v:g}' for n, v in coeffs.items())}): "
            f"{k.w}x{k.h} -> pinhole {lens.intrinsics.w}x{lens.intrinsics.h}")
    return lenses[key]


def shared_camera(frames: list[Frame]) -> Poses:
    """Poses whose shared camera is the most common one; only frames with another camera carry their own."""
    counts: dict[Intrinsics, int] = {}
    for f in frames:
        counts[f.k] = counts.get(f.k, 0) + 1
    k = max(counts, key=counts.get)
    return Poses(k, [Frame(f.file_path, f.c2w, f.split, None if f.k == k else f.k) for f in frames])


MAX_MODEL_BYTES = 1 << 30  # per file of a COLMAP model: checked before pycolmap reads (and allocates for) it


def import_colmap(folder: Path, work: Path, opts: ReconstructOptions) -> Manifest:
    """A COLMAP model beside its photos (images/): SfM already done; it goes through undistortion, the floor
    and the metric scale as SfM's own models do. Photos it names that are missing are skipped and named."""
    import pycolmap

    pycolmap.logging.minloglevel = 2
    model = colmap_model(folder)
    for f in model.iterdir():
        if f.is_file() and f.stat().st_size > MAX_MODEL_BYTES:
            raise ArtifactError(f"{f}: {f.stat().st_size} bytes; a COLMAP model file this large is refused")
    check_colmap_counts(model)
    try:
        rec = pycolmap.Reconstruction(model)
    except Exception as e:  # noqa: BLE001 -- pybind11 maps COLMAP's C++ errors to RuntimeError, IndexError, ...
        raise ArtifactError(f"{model}: not a readable COLMAP model ({str(e).splitlines()[0][:200]})") from None
    raw, missing, n = work / "raw", [], 0
    for img in sorted(rec.images.values(), key=lambda i: i.name):
        if not img.has_pose:
            continue
        if Path(img.name).is_absolute() or ".." in Path(img.name).parts:
            raise ArtifactError(f"{model}: image name {img.name!r} points outside {folder / 'images'}")
        try:
            src = resolve_image(folder / "images", img.name)
        except MissingImage:
            missing.append(img.name)
            rec.deregister_frame(img.frame_id)
            continue
        cam = rec.cameras[img.camera_id]
        with Image.open(src) as im:  # the model was made from the photos as stored, EXIF ignored
            if im.size != (cam.width, cam.height):
                raise ArtifactError(f"{src}: the photo is {im.size[0]}x{im.size[1]} but its camera in {model} "
                                    f"is {cam.width}x{cam.height}")
        resize_into(src, raw / img.name, opts.max_side, upright=False)
        n += 1
    if missing:
        log(f"warning: {len(missing)} of {len(missing) + n} photos of the model are missing and skipped: "
            f"{_names(missing)}")
    if n < MIN_IMAGES:
        raise ArtifactError(f"{model}: {n} posed photo(s) found in {folder / 'images'}; at least {MIN_IMAGES} "
                            "are needed")
    for cam_id, cam in rec.cameras.items():
        cam.rescale(*fitted_size((cam.width, cam.height), opts.max_side))
        rec.cameras[cam_id] = cam
    (work / "model").mkdir()
    rec.write(work / "model")
    log(f"poses from the COLMAP model {model} ({n} photos): structure from motion skipped")
    return posed_from_model(work / "model", raw, work, opts,
                            {"photos": n + len(missing), "missing": missing, "mapper": "COLMAP model's"})


def check_colmap_counts(model: Path) -> None:
    """Every count in a binary model's images.bin and points3D.bin fits in the bytes left after it, checked
    before pycolmap reads (and allocates for) them: an 86-byte file claiming 1e8 points made it allocate until
    memory ran out. (rigs.bin and frames.bin, small, are left to pycolmap.)"""
    import struct

    def walk(path: Path, item) -> None:
        if not path.is_file():
            return
        data = path.read_bytes()
        at, end = 8, len(data)
        if end < 8:
            raise ArtifactError(f"{path}: truncated")
        (n,) = struct.unpack_from("<Q", data, 0)
        for _ in range(n):
            at = item(data, at)
            if at > end:
                raise ArtifactError(f"{path}: its counts claim more than the file holds ({end} bytes)")

    def image(data: bytes, at: int) -> int:
        at = data.find(b"\0", at + 64) + 1  # id, rotation, translation, camera id: 64 bytes; then the name
        if at == 0 or at + 8 > len(data):
            return len(data) + 1
        return at + 8 + 24 * struct.unpack_from("<Q", data, at)[0]  # x, y, point id per 2D point

    def point(data: bytes, at: int) -> int:
        if at + 51 > len(data):  # id, xyz, rgb, error, then the track length
            return len(data) + 1
        return at + 51 + 8 * struct.unpack_from("<Q", data, at + 43)[0]  # image id, point index per element

    walk(model / "images.bin", image)
    walk(model / "points3D.bin", point)


# LLFF's rotation columns are the camera's down, right and back; OpenGL's are right, up (-down), back.
LLFF_DOWN_RIGHT_BACK = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])  # R_gl = R_llff @ this


def import_llff(folder: Path, work: Path, opts: ReconstructOptions) -> Manifest:
    """LLFF's poses_bounds.npy: per photo (in name order) a 3x5 [rotation | centre | height width focal] in
    LLFF's axes (down, right, back) and the near and far depth of what it sees. The box holds every camera's
    view between its near and far bound; the scale is COLMAP's, kept (no points to find a floor in)."""
    path = folder / "poses_bounds.npy"
    try:
        arr = np.load(path, allow_pickle=False, mmap_mode="r")
    except (OSError, ValueError) as e:
        raise ArtifactError(f"{path}: not a numpy array file ({e})") from None
    if arr.ndim != 2 or arr.shape[1] != 17 or not 0 < arr.shape[0] <= 100_000 or arr.dtype.kind != "f":
        raise ArtifactError(f"{path}: shape {arr.shape} ({arr.dtype}); LLFF's is [photos, 17] floats")
    arr = np.asarray(arr, dtype=np.float64)
    if not np.isfinite(arr).all():
        raise ArtifactError(f"{path}: contains NaN or inf")
    root = folder / "images"
    photos = sorted(p for p in root.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES) if root.is_dir() else []
    if len(photos) != len(arr):
        raise ArtifactError(f"{path}: {len(arr)} poses for {len(photos)} photos in {root}")
    frames, corners = [], []
    for i, (row, src) in enumerate(zip(arr, photos, strict=True)):
        m = row[:15].reshape(3, 5)
        c2w = np.eye(4)
        c2w[:3, :3], c2w[:3, 3] = m[:, :3] @ LLFF_DOWN_RIGHT_BACK, m[:, 3]
        c2w = check_rigid(c2w, f"{path} row {i}")
        h, w, f = m[:, 4]
        near, far = row[15:17]
        if not (f > 0 and 0 < w <= MAX_SIDE and 0 < h <= MAX_SIDE and 0 < near < far < 1e6):
            raise ArtifactError(f"{path} row {i}: height {h:g}, width {w:g}, focal {f:g}, near {near:g}, far "
                                f"{far:g}: expected positive sizes up to {MAX_SIDE}, focal > 0, 0 < near < far < 1e6")
        k0 = Intrinsics(f, f, w / 2, h / 2, int(round(w)), int(round(h)))
        k = photo_camera(k0, photo_size(src), opts.max_side, src)
        resize_into(src, work / "images" / src.name, opts.max_side)
        split = "test" if i % opts.test_every == opts.test_every - 1 else "train"
        frames.append(Frame(f"images/{src.name}", c2w, split, k))
        corners.append(frustum_corners(c2w, k, near, far))
    pts = np.concatenate(corners)
    lo, hi = pts.min(0), pts.max(0)
    write_transforms(work / "transforms.json", shared_camera(frames))
    log(f"poses from {path.name} for {len(frames)} photos: structure from motion skipped")
    return Manifest(aabb=np.stack([lo - 0.05 * (hi - lo), hi + 0.05 * (hi - lo)]), source="given-poses",
                    unbounded=bool(opts.unbounded),
                    extra={"registered": len(frames), "photos": len(frames), "missing": []})


def frustum_corners(c2w: np.ndarray, k: Intrinsics, near: float, far: float) -> np.ndarray:
    """The 8 corners of what a camera sees between depths near and far.  [8, 3]"""
    xy = np.array([[0, 0], [k.w, 0], [0, k.h], [k.w, k.h]], dtype=np.float64)
    d = np.c_[(xy[:, 0] - k.cx) / k.fl_x, -(xy[:, 1] - k.cy) / k.fl_y, -np.ones(4)]
    cam = np.concatenate([d * near, d * far])
    return cam @ c2w[:3, :3].T + c2w[:3, 3]


def aabb_scale(meta: dict, where) -> float:
    """instant-ngp's `aabb_scale`: how many times larger than the object the scene is (1 .. 128)."""
    try:
        s = float(meta.get("aabb_scale", 1))
    except (TypeError, ValueError):
        raise ArtifactError(f"{where}: aabb_scale is not a number") from None
    if not 1 <= s <= 128:
        raise ArtifactError(f"{where}: aabb_scale {s} is out of range (1 to 128)")
    return s


def camera_groups(photos: list[Path], sizes: list[tuple[int, int]]) -> list[list[str]]:
    """The photos' names, one list per camera: per size and EXIF camera (portrait and landscape photos of one
    phone are two cameras)."""
    groups: dict[tuple, list[str]] = {}
    for p, size in zip(photos, sizes, strict=True):
        groups.setdefault(camera_key(p, size), []).append(p.name)
    if len(groups) > 1:
        each = [f"{w}x{h} {make} {model}".strip() + f": {len(v)}" for ((w, h), make, model, _), v in groups.items()]
        log(f"cameras: {len(groups)} ({'; '.join(each)} photos)")
    return list(groups.values())


def registered_names(rec) -> list[str]:
    return sorted(img.name for img in rec.images.values() if img.has_pose) if rec is not None else []


def largest(models: dict):
    return max(models.values(), key=lambda r: r.num_reg_images()) if models else None


def _incremental(db: Path, raw: Path, out: Path):
    import pycolmap

    opts = pycolmap.IncrementalPipelineOptions()
    opts.random_seed, opts.num_threads = 0, -1
    return largest(pycolmap.incremental_mapping(db, raw, out, opts))


def _global(db: Path, raw: Path, out: Path):
    import pycolmap

    opts = pycolmap.GlobalPipelineOptions()
    opts.random_seed = 0
    return largest(pycolmap.global_mapping(db, raw, out, opts))


def map_photos(db: Path, raw: Path, work: Path, n: int, mapper: str = "auto"):
    """Incremental mapping, then (auto) global mapping (GLOMAP) when it left photos out; the model that
    registers more photos is kept. Incremental first: on the room, fox and sceaux both register every photo
    and incremental takes half the time (make bench-sfm); global is the one that holds when a wrong first
    pair sends incremental astray."""
    best, how, most = None, None, -1
    for name in ("incremental", "global") if mapper == "auto" else (mapper,):
        t0 = time.perf_counter()
        rec = (_incremental if name == "incremental" else _global)(db, raw, work / name)
        got = len(registered_names(rec))
        log(f"mapping ({name}): {got}/{n} photos registered in {time.perf_counter() - t0:.1f}s")
        if got > most:
            best, how, most = rec, name, got
        if most == n:
            break
    return best, how


def check_focal(rec, photos: list[Path], sizes: list[tuple[int, int]]) -> None:
    """EXIF's focal length is only a check on what mapping found (forcing it made real sets diverge)."""
    by_name = {p.name: (p, size) for p, size in zip(photos, sizes, strict=True)}
    seen = set()
    for img in sorted(rec.images.values(), key=lambda i: i.name):
        if not img.has_pose or img.camera_id in seen:
            continue
        seen.add(img.camera_id)
        path, (w, h) = by_name[img.name]
        exif, found = exif_focal_px(path, w, h), float(rec.cameras[img.camera_id].mean_focal_length())
        if exif:
            off = abs(found - exif) / exif
            log(f"focal length ({w}x{h}): {found:.1f} px found; EXIF says {exif:.1f} px ({100 * off:.0f}% apart"
                + ("; check the photos come from one camera and zoom)" if off > 0.25 else ")"))


def pinhole(cam) -> Intrinsics:
    """An undistorted COLMAP camera (PINHOLE or SIMPLE_PINHOLE) as intrinsics."""
    fx, fy, cx, cy = cam.params[:4] if cam.model.name == "PINHOLE" else (*cam.params[:1], *cam.params[:3])
    return Intrinsics(float(fx), float(fy), float(cx), float(cy), int(cam.width), int(cam.height))


def run_sfm(photos: list[Path], work: Path, opts: ReconstructOptions, ordered: bool = False) -> Manifest:
    import pycolmap

    pycolmap.logging.minloglevel = 2  # warnings and errors only: progress is ours to print
    raw = work / "raw"
    sizes = [resize_into(p, raw / p.name, opts.max_side) for p in photos]
    db = work / "database.db"
    t0 = time.perf_counter()
    extract(camera_groups(photos, sizes), raw, db, opts.max_features, log)
    match(db, len(photos), ordered, opts.matching, log)
    log(f"features and matches: {time.perf_counter() - t0:.1f}s")
    names = [p.name for p in photos]
    rec, how = map_photos(db, raw, work, len(names), opts.mapper)
    registered = registered_names(rec)
    missing = [n for n in names if n not in registered]
    if len(registered) < max(MIN_IMAGES, math.ceil(opts.min_registered_fraction * len(names))):
        raise ArtifactError(
            f"only {len(registered)} of {len(names)} photos registered"
            + (f"; not registered: {_names(why_not_registered(db, missing), 8)}" if missing else "")
            + " (photos need overlap and texture)"
        )
    if missing:
        log(f"warning: {len(missing)} photo(s) not registered: {_names(why_not_registered(db, missing), 8)}")
    check_focal(rec, photos, sizes)
    (work / "model").mkdir()
    rec.write(work / "model")
    extra = {"photos": len(names), "not_registered": missing, "mapper": how}
    return posed_from_model(work / "model", raw, work, opts, extra)


def posed_from_model(model: Path, photos: Path, work: Path, opts: ReconstructOptions, extra: dict) -> Manifest:
    """A COLMAP model (SfM units) -> the artifact: photos undistorted to pinhole, the scene normalised and put
    on its floor in metres, every n-th photo held out, the undistorted model kept in sparse/."""
    import pycolmap

    pycolmap.logging.minloglevel = 2  # warnings and errors only: progress is ours to print
    undist = work / "undistorted"
    pycolmap.undistort_images(undist, model, photos)
    rec = pycolmap.Reconstruction(undist / "sparse")
    imgs = sorted((img for img in rec.images.values() if img.has_pose), key=lambda i: i.name)
    c2ws = []
    for img in imgs:
        w2c = np.eye(4)
        w2c[:3, :4] = img.cam_from_world().matrix()
        c2w = np.linalg.inv(w2c)
        c2w[:3, 1:3] *= -1  # OpenCV camera axes (y down, z forward) -> OpenGL (y up, z back)
        c2ws.append(c2w)
    points = np.array([p.xyz for p in rec.points3D.values()]).reshape(-1, 3)
    if len(points) < 10:
        raise ArtifactError(f"{model}: {len(points)} 3D points; the model needs its points to box the scene")
    c2ws, aabb, world_from_sfm = normalise_sfm(np.stack(c2ws), points)
    scene_points = points @ world_from_sfm[:3, :3].T + world_from_sfm[:3, 3]
    xr, basis = align(scene_points, c2ws, opts.camera_height, log)
    frames = []
    for i, (img, c2w) in enumerate(zip(imgs, c2ws, strict=True)):
        (work / "images" / img.name).parent.mkdir(parents=True, exist_ok=True)
        shutil.move(undist / "images" / img.name, work / "images" / img.name)
        split = "test" if i % opts.test_every == opts.test_every - 1 else "train"
        frames.append(Frame(f"images/{img.name}", c2w, split, pinhole(rec.cameras[img.camera_id])))
    write_transforms(work / "transforms.json", shared_camera(frames))
    (work / "sparse").mkdir()
    rec.write(work / "sparse")  # the undistorted model in SfM units (world_from_sfm maps it): opens in COLMAP
    errors = rec.compute_mean_reprojection_error()
    extra = {"registered": len(imgs), **extra, "points3d": len(points), "mean_reprojection_error_px": errors,
             "world_from_sfm": world_from_sfm.tolist(), "alignment_found": {"scene_from_xr": xr.tolist(), **basis}}
    log(f"registered {len(imgs)}/{extra['photos']} photos ({extra['mapper']} mapping), {len(points)} points, "
        f"mean reprojection error {errors:.3f} px")
    for d in ("raw", "undistorted", "global", "incremental", "model", "stills"):
        shutil.rmtree(work / d, ignore_errors=True)
    for f in ("database.db", "visual-index.bin"):
        (work / f).unlink(missing_ok=True)
    outside = points_far_past(scene_points, aabb)
    unbounded = opts.unbounded if opts.unbounded is not None else outside > PAST_BOX
    log(f"{100 * outside:.1f}% of the points lie more than half the box past it: "
        + ("space past it is contracted (unbounded scene)" if unbounded else "the scene is its box"))
    return Manifest(aabb=aabb, source="sfm", extra={**extra, "points_past_box": outside}, scene_from_xr=xr,
                    unbounded=unbounded)


def points_far_past(points: np.ndarray, aabb: np.ndarray) -> float:
    """The fraction of points more than half the box's size past it: the box holds 96% of the points by
    construction, and a closed room's rest lie on its walls, not beyond (the SfM room: 3.4% past the box,
    and none of them far)."""
    centre, half = aabb.mean(0), (aabb[1] - aabb[0]) / 2
    return float(np.mean(np.abs((points - centre) / half).max(-1) > 2))


def given_on_floor(m: Manifest, work: Path, opts: ReconstructOptions) -> None:
    """Given poses put on their floor in metres when the camera height is told: points triangulated from
    the poses say where the floor is. Otherwise the poses' frame is kept, as metres with y = 0 the floor: the
    built-in room's is; a capture app's (ARKit, ARCore) is metric too."""
    if opts.camera_height is None:
        log("poses given: their frame is kept (units taken as metres, y = 0 as the floor); --camera-height M "
            "puts them on the floor found under the cameras, scaled so the cameras stand M metres above it")
        return
    poses = read_transforms(work / "transforms.json")
    rec = triangulate(poses, work / "images", work, opts.matching, opts.max_features, log)
    xr, basis = place_on_floor(poses, rec, opts.camera_height, log)
    (work / "sparse").mkdir()
    rec.write(work / "sparse")  # in the poses' frame: opens in COLMAP
    shutil.rmtree(work / "triangulated", ignore_errors=True)
    m.scene_from_xr = xr
    m.extra.update({"points3d": rec.num_points3D(), "world_from_sfm": np.eye(4).tolist(),
                    "alignment_found": {"scene_from_xr": xr.tolist(), **basis}})


IMPORTERS = {"transforms": import_poses, "colmap": import_colmap, "llff": import_llff}


def video_stills(clip: Path, folder: Path, opts: ReconstructOptions) -> list[Path]:
    paths = write_stills(clip, folder, opts.stills, log, opts.max_side)
    if len(paths) < MIN_IMAGES:
        raise ArtifactError(f"{clip}: {len(paths)} distinct still(s); structure from motion needs at least "
                            f"{MIN_IMAGES} views from different places")
    return paths


ADDED_OPTIONS = {"unbounded": None, "matching": "auto"}  # options that came after artifacts were first made


def options_json(opts: ReconstructOptions) -> str:
    """The options as hashed with the inputs; an option added later is left out at its default, as it was
    before it existed (an artifact made then is not remade)."""
    d = {k: v for k, v in opts.__dict__.items() if not (k in ADDED_OPTIONS and v == ADDED_OPTIONS[k])}
    return json.dumps(d, sort_keys=True)


def reconstruct(photos: Path, out: Path, opts: ReconstructOptions | None = None) -> Manifest:
    """Make (or refresh) the scene artifact OUT from the photo set PHOTOS."""
    opts = opts or ReconstructOptions()
    photos, out = Path(photos), Path(out)
    video = is_clip(photos)
    kind, inputs = (None, []) if opts.force_sfm or video else pose_source(photos) or (None, [])
    if kind:  # hash the pose files and the photos they name
        inputs += sorted(q for q in photos.rglob("*") if q.suffix.lower() in IMAGE_SUFFIXES)
    else:
        inputs = [photos] if video else list_photos(photos)
    digest = sha256_files(inputs, extra=options_json(opts))
    if (out / "scene.json").is_file():
        try:
            if read_manifest(out).inputs_sha256 == digest:
                log(f"{out}: inputs unchanged, reconstruction skipped")
                return read_manifest(out)
        except ArtifactError:
            pass  # an unreadable old manifest is simply replaced
    out.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        if kind:
            manifest = IMPORTERS[kind](photos, work, opts)
            if kind != "colmap":  # a COLMAP model has its points, and is put on its floor as SfM's are
                given_on_floor(manifest, work, opts)
        elif video:
            manifest = run_sfm(video_stills(photos, work / "stills", opts), work, opts, ordered=True)
        else:
            manifest = run_sfm(inputs, work, opts)
        manifest.inputs_sha256 = digest
        write_manifest(work, manifest)
        out.mkdir(exist_ok=True)
        # New poses make any trained model stale.
        for stale in ("images", "sparse", "model.pt", "metrics.json"):
            p = out / stale
            shutil.rmtree(p) if p.is_dir() else p.unlink(missing_ok=True)
        for name in ("images", "sparse", "transforms.json", "scene.json"):
            if (work / name).exists():
                (work / name).replace(out / name)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return manifest
