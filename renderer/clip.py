"""Video in: the sharp, well-spread stills of a clip, for structure from motion.

The clip is cut into as many equal stretches of time as stills are wanted, and each stretch gives its sharpest
frame (variance of the Laplacian, the usual focus measure; motion blur is what spoils handheld video). A still
that shows what the previous one showed (the camera stood still) is dropped. One pass, one frame held per
stretch, scaled to the artifact's size: a long 4K clip never sits in memory. The display rotation a phone
records is applied, as EXIF orientation is for photos.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from .artifact import ArtifactError

VIDEO_SUFFIXES = (".mp4", ".mov", ".m4v", ".mkv", ".webm", ".avi")
MAX_PIXELS = 8192 * 8192  # a frame larger than this is not a phone's or a camera's
MAX_SECONDS = 30 * 60  # of clip decoded: longer is a mistake, or an attack on the decoder's time
MAX_FRAMES = MAX_SECONDS * 240  # frames decoded, whatever their timestamps say
STILL_DIFF = 2.0  # mean absolute difference (of 255) below which two thumbnails show the same view


@dataclass
class Still:
    time: float
    sharpness: float
    image: Image.Image


def is_clip(path: Path) -> bool:
    return Path(path).is_file() and Path(path).suffix.lower() in VIDEO_SUFFIXES


def sharpness(gray: np.ndarray) -> float:
    """Variance of the Laplacian of a grayscale image: high when edges are crisp."""
    g = gray.astype(np.float32)
    lap = 4 * g[1:-1, 1:-1] - g[:-2, 1:-1] - g[2:, 1:-1] - g[1:-1, :-2] - g[1:-1, 2:]
    return float(lap.var())


def thumbnail(im: Image.Image, side: int) -> np.ndarray:
    """Grayscale, longest side `side`, as float32."""
    s = side / max(im.size)
    return np.asarray(im.convert("L").resize((max(1, round(im.width * s)), max(1, round(im.height * s)))),
                      dtype=np.float32)


def gray(frame, side: int) -> np.ndarray:
    """A decoded frame in grayscale, scaled by the decoder's scaler to longest side `side` (cheaper than RGB)."""
    s = min(1.0, side / max(frame.width, frame.height))
    w, h = max(2, round(frame.width * s)), max(2, round(frame.height * s))
    return frame.reformat(width=w, height=h, format="gray").to_ndarray()


def upright(frame, max_side: int = 1 << 13) -> Image.Image:
    """A decoded frame as shown, longest side at most max_side: PyAV's rotation is counter-clockwise degrees
    from the display matrix."""
    s = min(1.0, max_side / max(frame.width, frame.height))
    im = frame.to_image(width=max(1, round(frame.width * s)), height=max(1, round(frame.height * s)))
    turns = round(frame.rotation / 90) % 4
    return im.rotate(90 * turns, expand=True) if turns else im


def stills(clip: Path, n: int, log, max_side: int = 1 << 13):
    """The sharpest frame of each of n equal stretches of the clip, near-repeats dropped, at most n of them,
    each scaled down to max_side (one held at a time: yielded as it is picked)."""
    import av

    try:
        container = av.open(str(clip))
    except (av.error.FFmpegError, OSError) as e:
        raise ArtifactError(f"{clip}: not a video ({e})") from None
    with container:
        if not container.streams.video:
            raise ArtifactError(f"{clip}: has no video stream")
        stream = container.streams.video[0]
        w, h = stream.codec_context.width, stream.codec_context.height
        if not 0 < w * h <= MAX_PIXELS:
            raise ArtifactError(f"{clip}: frames of {w}x{h} pixels are out of range (at most {MAX_PIXELS})")
        stream.thread_type = "AUTO"
        length = duration(container, stream)
        window = length / n if length else 0.5
        log(f"video: {w}x{h}, {f'{length:.1f}s' if length else 'length unknown'}; "
            f"the sharpest frame of every {window:.2f}s")
        try:
            for i, still in enumerate(pick(decoded(container, stream, clip), window, log, max_side)):
                yield still
                if i + 1 == n:  # a header that lied about the length gives no more than asked for
                    return
        except av.error.FFmpegError as e:
            raise ArtifactError(f"{clip}: cannot decode the video ({e})") from None


def duration(container, stream) -> float | None:
    if stream.duration and stream.time_base:
        return float(stream.duration * stream.time_base)
    return container.duration / 1e6 if container.duration else None


def decoded(container, stream, clip: Path):
    """(seconds, frame) of every frame, up to MAX_SECONDS of clip and MAX_FRAMES frames, each checked in size
    (a stream may change resolution midway)."""
    start = None
    for count, frame in enumerate(container.decode(stream)):
        if count >= MAX_FRAMES:
            raise ArtifactError(f"{clip}: more than {MAX_FRAMES} frames; cut it to the walk through the place")
        if not 0 < frame.width * frame.height <= MAX_PIXELS:
            raise ArtifactError(f"{clip}: a frame of {frame.width}x{frame.height} pixels is out of range")
        if frame.time is None:
            continue
        start = frame.time if start is None else start
        t = frame.time - start
        if t > MAX_SECONDS:
            raise ArtifactError(f"{clip}: longer than {MAX_SECONDS // 60} minutes; cut it to the walk through "
                                "the place")
        yield t, frame


def pick(frames, window: float, log, max_side: int):
    """The sharpest of each window of time, skipping one that repeats the last still kept."""
    best, last, repeats = None, None, 0
    for t, frame in frames:
        if best is not None and int(t / window) != int(best.time / window):
            if keep(best, last):
                last = best
                yield best
            else:
                repeats += 1
            best = None
        score = sharpness(gray(frame, 480))
        if best is None or score > best.sharpness:
            best = Still(t, score, upright(frame, max_side))
    if best is not None and keep(best, last):
        yield best
    elif best is not None:
        repeats += 1
    if repeats:
        log(f"video: {repeats} stretch(es) left out: the camera stood still")


def keep(still: Still, last: Still | None) -> bool:
    if last is None:
        return True
    a, b = thumbnail(still.image, 64), thumbnail(last.image, 64)
    return a.shape != b.shape or float(np.abs(a - b).mean()) >= STILL_DIFF


def write_stills(clip: Path, folder: Path, n: int, log, max_side: int) -> list[Path]:
    """The clip's stills as JPEGs in folder, named in time order (SfM matches neighbours in name order)."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i, s in enumerate(stills(clip, n, log, max_side)):
        p = folder / f"frame_{i:05d}.jpg"
        s.image.convert("RGB").save(p, quality=95)
        paths.append(p)
    log(f"video: {len(paths)} stills from {clip.name}")
    return paths
