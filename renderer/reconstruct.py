"""Photos -> posed photos: the scene artifact's poses, by SfM or from poses already given.

A photo set with poses (transforms.json, or NeRF-synthetic transforms_{train,val,test}.json)
skips SfM. Otherwise pycolmap runs SIFT extraction, exhaustive matching and incremental
mapping; the largest model is kept, undistorted to pinhole, and the scene is normalised:
rotated so the mean camera up is +y, centred, and boxed around the sparse points.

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
from PIL import ExifTags, Image, UnidentifiedImageError

from .artifact import (
    IMAGE_SUFFIXES,
    ArtifactError,
    Frame,
    Manifest,
    Poses,
    read_manifest,
    read_transforms,
    resolve_image,
    sha256_files,
    write_manifest,
    write_transforms,
)
from .camera import Intrinsics

MIN_IMAGES = 3


@dataclass
class ReconstructOptions:
    max_side: int = 800  # longest image side in the artifact
    force_sfm: bool = False  # run SfM even when the photo set carries poses
    min_registered_fraction: float = 0.5  # fewer registered photos than this is an error
    test_every: int = 8  # every n-th registered photo is held out for evaluation (SfM scenes)
    max_features: int = 4096


def log(msg: str) -> None:
    print(msg, flush=True)


# -- photo sets -------------------------------------------------------------------
def list_photos(folder: Path) -> list[Path]:
    """The photos of a folder (images/ inside it if present), checked to decode and agree in size."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ArtifactError(f"{folder}: not a folder")
    root = folder / "images" if (folder / "images").is_dir() else folder
    photos = sorted(p for p in root.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())
    others = [p.name for p in root.iterdir() if p.is_file() and p not in photos]
    if not photos:
        hint = f" (found only {', '.join(others[:5])})" if others else ""
        raise ArtifactError(f"{root}: no photos (.png, .jpg){hint}")
    if len(photos) < MIN_IMAGES:
        raise ArtifactError(f"{root}: {len(photos)} photo(s); structure from motion needs at least {MIN_IMAGES}")
    sizes = {}
    for p in photos:
        try:
            with Image.open(p) as im:
                im.load()  # decodes the whole file: a truncated JPEG fails here, not in SfM
                sizes.setdefault(im.size, []).append(p.name)
        except (OSError, UnidentifiedImageError, Image.DecompressionBombError, ValueError) as e:
            raise ArtifactError(f"{p}: not a readable image ({e})") from None
    if len(sizes) > 1:
        desc = "; ".join(f"{w}x{h}: {', '.join(n[:3])}{'...' if len(n) > 3 else ''}" for (w, h), n in sizes.items())
        raise ArtifactError(f"{root}: photos differ in size ({desc}); one camera per photo set is supported")
    return photos


def exif_focal_px(path: Path, w: int, h: int) -> float | None:
    """Focal length in pixels from EXIF (35 mm equivalent), or None."""
    with Image.open(path) as im:
        sub = im.getexif().get_ifd(0x8769)
    tags = {ExifTags.TAGS.get(k, k): v for k, v in sub.items()}
    f35 = tags.get("FocalLengthIn35mmFilm")
    if f35:
        return float(f35) / 36.0 * max(w, h)
    return None


def resize_into(src: Path, dst: Path, max_side: int) -> tuple[int, int]:
    """Copy a photo, scaled down to max_side; returns the copy's size."""
    try:
        return _resize_into(src, dst, max_side)
    except (OSError, UnidentifiedImageError, Image.DecompressionBombError, ValueError) as e:
        raise ArtifactError(f"{src}: not a readable image ({e})") from None


def _resize_into(src: Path, dst: Path, max_side: int) -> tuple[int, int]:
    with Image.open(src) as im:
        im.load()
        s = min(1.0, max_side / max(im.size))
        if s < 1.0:
            im = im.resize((round(im.width * s), round(im.height * s)), Image.Resampling.LANCZOS)
        dst.parent.mkdir(parents=True, exist_ok=True)
        if dst.suffix.lower() in (".jpg", ".jpeg"):
            im.convert("RGB").save(dst, quality=95)
        else:
            im.save(dst)
        return im.size


def given_pose_files(folder: Path) -> list[tuple[Path, str | None]]:
    folder = Path(folder)
    if (folder / "transforms.json").is_file():
        return [(folder / "transforms.json", None)]
    split_files = [(folder / f"transforms_{s}.json", s) for s in ("train", "val", "test")]
    return [(p, s) for p, s in split_files if p.is_file()]


# -- normalisation ----------------------------------------------------------------
def rotation_to(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation taking unit vector a to unit vector b."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    v, c = np.cross(a, b), float(np.dot(a, b))
    if c < -1 + 1e-9:  # opposite: rotate pi about any axis perpendicular to a
        axis = np.cross(a, [1, 0, 0] if abs(a[0]) < 0.9 else [0, 1, 0])
        axis /= np.linalg.norm(axis)
        return 2 * np.outer(axis, axis) - np.eye(3)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1 + c)


def focus_box(c2ws: np.ndarray) -> np.ndarray:
    """Box of an outside-in capture: around the point nearest all optical axes."""
    o, d = c2ws[:, :3, 3], -c2ws[:, :3, 2]
    a = sum(np.eye(3) - np.outer(di, di) for di in d)
    b = sum((np.eye(3) - np.outer(di, di)) @ oi for oi, di in zip(o, d, strict=True))
    centre = np.linalg.lstsq(a, b, rcond=None)[0]
    half = 0.375 * float(np.median(np.linalg.norm(o - centre, axis=1)))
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
def import_poses(folder: Path, work: Path, opts: ReconstructOptions) -> Manifest:
    files = given_pose_files(folder)
    frames, k, aabb, sizes = [], None, None, {}
    for path, split in files:
        poses = read_transforms(path, split)
        k = k or poses.intrinsics
        meta = json.loads(path.read_text())
        if "aabb" in meta:
            aabb = np.asarray(meta["aabb"], dtype=np.float64)
        for f in poses.frames:
            src = resolve_image(path.parent, f.file_path)
            rel = f"images/{f.split}/{src.name}" if split else f"images/{src.name}"
            size = resize_into(src, work / rel, opts.max_side)
            sizes.setdefault(size, []).append(src.name)
            frames.append(Frame(rel, f.c2w, f.split))
    if len(sizes) > 1:  # one set of intrinsics describes them all: mixed sizes would be placed wrongly
        desc = "; ".join(f"{w}x{h}: {', '.join(n[:3])}{'...' if len(n) > 3 else ''}" for (w, h), n in sizes.items())
        raise ArtifactError(f"{folder}: the posed photos differ in size ({desc}); their transforms give one camera")
    k = k.scaled(*size)
    c2ws = np.stack([f.c2w for f in frames])
    if aabb is None:
        aabb = focus_box(c2ws[[f.split == "train" for f in frames]] if split else c2ws)
    write_transforms(work / "transforms.json", Poses(k, frames))
    log(f"poses given for {len(frames)} photos: structure from motion skipped")
    return Manifest(aabb=aabb, source="given-poses", extra={"registered": len(frames), "photos": len(frames)})


def run_sfm(photos: list[Path], work: Path, opts: ReconstructOptions) -> Manifest:
    import pycolmap

    pycolmap.logging.minloglevel = 2  # warnings and errors only: progress is ours to print
    raw = work / "raw"
    sizes = [resize_into(p, raw / p.name, opts.max_side) for p in photos]
    w, h = sizes[0]
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = "SIMPLE_RADIAL"
    focal = exif_focal_px(photos[0], w, h)
    if focal:
        reader.camera_params = f"{focal},{w / 2},{h / 2},0"
        log(f"focal length from EXIF: {focal:.1f} px at {w}x{h}")
    extract = pycolmap.FeatureExtractionOptions()
    extract.sift.max_num_features = opts.max_features
    db = work / "database.db"
    t0 = time.perf_counter()
    pycolmap.extract_features(db, raw, camera_mode=pycolmap.CameraMode.SINGLE, reader_options=reader,
                              extraction_options=extract, device=pycolmap.Device.auto)
    pycolmap.match_exhaustive(db, device=pycolmap.Device.auto)
    log(f"features and matches: {time.perf_counter() - t0:.1f}s")
    mapper = pycolmap.IncrementalPipelineOptions()
    mapper.random_seed = 0
    mapper.num_threads = -1
    t0 = time.perf_counter()
    models = pycolmap.incremental_mapping(db, raw, work / "sparse", mapper)
    log(f"incremental mapping: {time.perf_counter() - t0:.1f}s, {len(models)} model(s)")
    names = [p.name for p in photos]
    rec = max(models.values(), key=lambda r: r.num_reg_images()) if models else None
    registered = sorted(img.name for img in rec.images.values() if img.has_pose) if rec else []
    missing = [n for n in names if n not in registered]
    if len(registered) < max(MIN_IMAGES, math.ceil(opts.min_registered_fraction * len(names))):
        raise ArtifactError(
            f"only {len(registered)} of {len(names)} photos registered"
            + (f"; not registered: {', '.join(missing)}" if missing else "")
            + " (photos need overlap and texture)"
        )
    if missing:
        log(f"warning: {len(missing)} photo(s) not registered: {', '.join(missing)}")
    (work / "model").mkdir()
    rec.write(work / "model")
    undist = work / "undistorted"
    pycolmap.undistort_images(undist, work / "model", raw)
    rec = pycolmap.Reconstruction(undist / "sparse")
    cam = next(iter(rec.cameras.values()))
    fx, fy, cx, cy = cam.params[:4] if cam.model.name == "PINHOLE" else (*cam.params[:1], *cam.params[:3])
    k = Intrinsics(float(fx), float(fy), float(cx), float(cy), int(cam.width), int(cam.height))
    imgs = sorted((img for img in rec.images.values() if img.has_pose), key=lambda i: i.name)
    c2ws = []
    for img in imgs:
        w2c = np.eye(4)
        w2c[:3, :4] = img.cam_from_world().matrix()
        c2w = np.linalg.inv(w2c)
        c2w[:3, 1:3] *= -1  # OpenCV camera axes (y down, z forward) -> OpenGL (y up, z back)
        c2ws.append(c2w)
    points = np.array([p.xyz for p in rec.points3D.values()])
    c2ws, aabb, world_from_sfm = normalise_sfm(np.stack(c2ws), points)
    frames = []
    (work / "images").mkdir()
    for i, (img, c2w) in enumerate(zip(imgs, c2ws, strict=True)):
        shutil.move(undist / "images" / img.name, work / "images" / img.name)
        split = "test" if i % opts.test_every == opts.test_every - 1 else "train"
        frames.append(Frame(f"images/{img.name}", c2w, split))
    write_transforms(work / "transforms.json", Poses(k, frames))
    errors = rec.compute_mean_reprojection_error()
    extra = {"registered": len(imgs), "photos": len(names), "not_registered": missing,
             "points3d": len(points), "mean_reprojection_error_px": errors, "world_from_sfm": world_from_sfm.tolist()}
    log(f"registered {len(imgs)}/{len(names)} photos, {len(points)} points, "
        f"mean reprojection error {errors:.3f} px")
    for d in ("raw", "undistorted", "sparse", "model"):
        shutil.rmtree(work / d, ignore_errors=True)
    (work / "database.db").unlink(missing_ok=True)
    return Manifest(aabb=aabb, source="sfm", extra=extra)


def reconstruct(photos: Path, out: Path, opts: ReconstructOptions | None = None) -> Manifest:
    """Make (or refresh) the scene artifact OUT from the photo set PHOTOS."""
    opts = opts or ReconstructOptions()
    photos, out = Path(photos), Path(out)
    given = [] if opts.force_sfm else given_pose_files(photos)
    inputs = [p for p, _ in given] if given else list_photos(photos)
    if given:  # hash the pose files and the photos they name
        inputs += sorted(q for q in photos.rglob("*") if q.suffix.lower() in IMAGE_SUFFIXES)
    digest = sha256_files(inputs, extra=json.dumps(opts.__dict__, sort_keys=True))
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
        manifest = import_poses(photos, work, opts) if given else run_sfm(inputs, work, opts)
        manifest.inputs_sha256 = digest
        write_manifest(work, manifest)
        out.mkdir(exist_ok=True)
        # New poses make any trained model stale.
        for stale in ("images", "model.pt", "metrics.json"):
            p = out / stale
            shutil.rmtree(p) if p.is_dir() else p.unlink(missing_ok=True)
        for name in ("images", "transforms.json", "scene.json"):
            (work / name).replace(out / name)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return manifest
