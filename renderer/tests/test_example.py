"""The built-in scene's ground truth is right: its depth back-projects onto its own geometry."""

import numpy as np

from instantxr.renderer.artifact import read_transforms
from instantxr.renderer.camera import camera_directions
from instantxr.renderer.example import FURNITURE, ROOM, Box


def distance_to_box(p: np.ndarray, b: Box) -> np.ndarray:
    """Unsigned distance of points [n, 3] to the surface of an oriented box."""
    c, s = np.cos(b.yaw), np.sin(b.yaw)
    rot = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    q = (p - np.asarray(b.centre)) @ rot  # into the box frame
    d = np.abs(q) - np.asarray(b.size) / 2
    outside = np.linalg.norm(np.maximum(d, 0), axis=1)
    inside = np.minimum(d.max(1), 0)
    return np.abs(outside + inside)


def test_depth_back_projects_onto_the_scene_surfaces(example_photos):
    poses = read_transforms(example_photos / "transforms.json")
    room = Box(tuple(ROOM.mean(0)), tuple(ROOM[1] - ROOM[0]), (0, 0, 0))
    for f in poses.frames[::5]:
        depth = np.load(example_photos / "depth" / (f.file_path.split("/")[-1][:-4] + ".npy"))
        d = camera_directions(poses.intrinsics).reshape(-1, 3) * depth.reshape(-1, 1)  # z = -1: t is depth
        p = d @ f.c2w[:3, :3].T + f.c2w[:3, 3]
        dist = np.min([distance_to_box(p, b) for b in [room, *FURNITURE]], axis=0)
        assert np.median(dist) < 1e-3
        assert np.quantile(dist, 0.99) < 1e-2


def test_views_are_distinct_and_textured(example_photos):
    from PIL import Image

    imgs = [np.asarray(Image.open(p)) for p in sorted((example_photos / "images").glob("*.png"))[:4]]
    assert len(imgs) == 4 and imgs[0].shape == (120, 160, 3)
    for im in imgs:
        assert im.std() > 15  # detail everywhere, not flat colour
    assert np.abs(imgs[0].astype(int) - imgs[1]).mean() > 10


def test_gl_then_torch_training_in_one_process(tmp_path):
    """Mesa's llvmpipe and torch's lazily imported triton must coexist (they used to segfault)."""
    import subprocess
    import sys

    code = (
        "from instantxr.renderer.gl import create_context; create_context()\n"
        "import torch._dynamo\n"
        "print('ok')\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0 and "ok" in r.stdout, r.stderr[-2000:]
