"""Loading a scene artifact's photos and poses as tensors, and the rays of pixels."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from PIL import Image
from torch import Tensor

from ..artifact import ArtifactError, Frame, read_transforms, resolve_image
from ..camera import Intrinsics, pixel_rays

MAX_PIXELS = 1 << 29  # of one split's photos, held in memory (uint8): 1.5 GiB of RGB


class Views:
    """The photos of one split, each with its own camera (sizes may differ: portrait beside landscape).

    Their pixels are kept end to end, rows first, so a batch draws uniformly over every pixel of the set."""

    def __init__(self, pixels: Tensor, c2w: Tensor, cameras: list[Intrinsics], names: list[str]):
        self.pixels = pixels  # [P, c] uint8, c = 3 or 4 (RGBA: random background in training)
        self.c2w = c2w  # [n, 4, 4] float32
        self.cameras, self.names = cameras, names
        dev = pixels.device
        counts = torch.tensor([k.w * k.h for k in cameras], device=dev)
        self.start = torch.cumsum(counts, 0) - counts  # [n] first pixel of each view
        self.width = torch.tensor([k.w for k in cameras], device=dev)
        self.lens = torch.tensor([[k.fl_x, k.fl_y, k.cx, k.cy] for k in cameras], device=dev, dtype=torch.float32)

    def __len__(self) -> int:
        return len(self.cameras)

    @property
    def opaque(self) -> bool:
        """Photos without alpha: every pixel saw something."""
        return self.pixels.shape[-1] == 3

    def to(self, dev) -> Views:
        return Views(self.pixels.to(dev), self.c2w.to(dev), self.cameras, self.names)

    def first(self, n: int) -> Views:
        end = int(self.start[n]) if n < len(self) else self.pixels.shape[0]
        return Views(self.pixels[:end], self.c2w[:n], self.cameras[:n], self.names[:n])

    def image(self, i: int) -> Tensor:
        """[h, w, c] uint8 of view i."""
        k, s = self.cameras[i], int(self.start[i])
        return self.pixels[s : s + k.w * k.h].view(k.h, k.w, -1)

    def sample(self, n: int, gen: torch.Generator) -> Tensor:
        """n pixel indices drawn uniformly over every pixel of the set."""
        return torch.randint(0, self.pixels.shape[0], (n,), device=self.pixels.device, generator=gen)

    def view_of(self, idx: Tensor) -> Tensor:
        """The view each pixel index belongs to."""
        return torch.searchsorted(self.start, idx, right=True) - 1

    def rays(self, idx: Tensor):
        """Rays of pixels by index (as `sample` gives them): origins, directions [n, 3], uint8 colours [n, c]."""
        img = self.view_of(idx)
        local = idx - self.start[img]
        w = self.width[img]
        fx, fy, cx, cy = self.lens[img].unbind(-1)
        o, d, _ = pixel_rays(Intrinsics(fx, fy, cx, cy, 0, 0), self.c2w[img], (local % w).float(), (local // w).float())
        return o, d, self.pixels[idx]

    def size_text(self) -> str:
        sizes = sorted({(k.w, k.h) for k in self.cameras})
        return ", ".join(f"{w}x{h}" for w, h in sizes)


def load_image(path: Path, size: tuple[int, int] | None = None) -> np.ndarray:
    """A photo as uint8 RGB(A), scaled down to size (its camera's): a photo of another shape than its camera,
    or smaller, is refused (its pixels would be placed wrongly)."""
    try:
        with Image.open(path) as im:
            w, h = im.size
            if size is not None and (abs(w * size[1] - h * size[0]) > 0.01 * w * h or w < size[0] or h < size[1]):
                raise ArtifactError(f"{path}: the photo is {w}x{h} but its camera is {size[0]}x{size[1]}")
            im.load()
            alpha = "A" in im.getbands() or (im.mode == "P" and "transparency" in im.info)
            im = im.convert("RGBA" if alpha else "RGB")
            if size is not None and im.size != size:
                im = im.resize(size, Image.Resampling.BOX)
            return np.asarray(im)
    except (OSError, ValueError, Image.DecompressionBombError) as e:
        raise ArtifactError(f"{path}: cannot decode image ({e})") from None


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
    cameras = [poses.camera(f).fitted(max_side) for f in frames]
    if sum(k.w * k.h for k in cameras) > MAX_PIXELS:
        raise ArtifactError(f"{scene}: {split} views hold {sum(k.w * k.h for k in cameras)} pixels, more than "
                            f"{MAX_PIXELS} in memory; train them smaller (--max-side)")
    imgs = [load_image(resolve_image(scene, f.file_path), (k.w, k.h)) for f, k in zip(frames, cameras, strict=True)]
    channels = max(im.shape[-1] for im in imgs)
    if channels == 4:  # RGBA beside RGB: the opaque photos get an opaque alpha
        imgs = [im if im.shape[-1] == 4 else np.dstack([im, np.full(im.shape[:2], 255, np.uint8)]) for im in imgs]
    pixels = torch.from_numpy(np.concatenate([im.reshape(-1, channels) for im in imgs]))
    c2w = torch.tensor(np.stack([f.c2w for f in frames]), dtype=torch.float32)
    return Views(pixels, c2w, cameras, [f.file_path for f in frames])



def gt_on_white(img) -> torch.Tensor:
    """A photo as float RGB in [0, 1], RGBA composited on white (the NeRF-synthetic convention)."""
    px = img.float() / 255.0
    if px.shape[-1] == 4:
        return px[..., :3] * px[..., 3:] + (1 - px[..., 3:])
    return px
