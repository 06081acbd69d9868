"""Loading a scene artifact's photos and poses as tensors, and the rays of pixels."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from PIL import Image
from torch import Tensor

from ..artifact import ArtifactError, Frame, read_transforms, resolve_image
from ..camera import Intrinsics


@dataclass
class Views:
    images: Tensor  # [n, h, w, c] uint8, c = 3 or 4 (RGBA: random background in training)
    c2w: Tensor  # [n, 4, 4] float32
    intrinsics: Intrinsics
    names: list[str]


def load_image(path: Path, size: tuple[int, int] | None = None) -> np.ndarray:
    try:
        with Image.open(path) as im:
            im.load()
            alpha = "A" in im.getbands() or (im.mode == "P" and "transparency" in im.info)
            im = im.convert("RGBA" if alpha else "RGB")
            if size is not None and im.size != size:
                im = im.resize(size, Image.Resampling.BOX)
            return np.asarray(im)
    except OSError as e:
        raise ArtifactError(f"{path}: cannot decode image ({e})") from e


def split_frames(scene: Path, split: str) -> list[Frame]:
    poses = read_transforms(Path(scene) / "transforms.json")
    frames = poses.split(split)
    if not frames and split == "val":
        frames = poses.split("test")  # a photo set with no val split validates on test views
    return frames


def load_views(scene: Path, split: str, max_side: int | None = None, limit: int | None = None) -> Views:
    scene = Path(scene)
    poses = read_transforms(scene / "transforms.json")
    frames = split_frames(scene, split)[:limit]
    if not frames:
        raise ArtifactError(f"{scene}: no {split} views")
    k = poses.intrinsics
    if max_side and max(k.w, k.h) > max_side:
        s = max_side / max(k.w, k.h)
        k = k.scaled(round(k.w * s), round(k.h * s))
    imgs = [load_image(resolve_image(scene, f.file_path), (k.w, k.h)) for f in frames]
    if len({im.shape for im in imgs}) != 1:
        raise ArtifactError(f"{scene}: {split} images differ in size or channels")
    c2w = torch.tensor(np.stack([f.c2w for f in frames]), dtype=torch.float32)
    return Views(torch.from_numpy(np.stack(imgs)), c2w, k, [f.file_path for f in frames])


def gt_on_white(img) -> torch.Tensor:
    """A photo as float RGB in [0, 1], RGBA composited on white (the NeRF-synthetic convention)."""
    px = img.float() / 255.0
    if px.shape[-1] == 4:
        return px[..., :3] * px[..., 3:] + (1 - px[..., 3:])
    return px
