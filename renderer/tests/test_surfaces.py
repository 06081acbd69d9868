"""Surfaces from the trained field, in XR metres: an asset dropped onto the table, a start spot clear of furniture."""

import json
import shutil
import subprocess
import sys

import numpy as np
import torch

from instantxr.renderer.artifact import Manifest, read_manifest
from instantxr.renderer.assets.placement import read_placements
from instantxr.renderer.daemon import start_view
from instantxr.renderer.example import FURNITURE
from instantxr.renderer.nerf import checkpoint
from instantxr.renderer.surfaces import heights_below


class Slabs:
    """A stand-in field in a scene of 2 units per metre: a faint sheet at 0.9 m over an opaque table top at
    0.77 m, over the floor."""

    scale = 2.0
    aabb = torch.tensor([[-2.0, -0.1, -2.0], [2.0, 3.0, 2.0]]) * scale

    def density(self, x):  # per scene unit
        y = x[:, 1] / self.scale
        return (2.0 * ((y > 0.895) & (y < 0.905)) + 1e4 * ((y > 0.74) & (y < 0.77)) + 1e4 * (y < 0.0)) / self.scale


def test_the_first_surface_below_is_where_the_light_is_half_blocked():
    """Not the mean depth: a faint sheet above the table would pull it up, a half-learned top down."""
    m = Manifest(aabb=np.zeros((2, 3)), scene_from_xr=np.diag([Slabs.scale] * 3 + [1.0]))
    h = heights_below(Slabs(), m, np.array([[0.0, 1.5, 0.0], [1.0, 0.5, 1.0], [0.3, 0.85, 0.0]]))
    np.testing.assert_allclose(h, [0.77, 0.0, 0.77], atol=0.006)


def inside_furniture(x: float, z: float, margin: float = 0.1) -> list[int]:
    """Indices of the example room's furniture whose footprint (turned by its yaw) holds (x, z)."""
    out = []
    for i, b in enumerate(FURNITURE):
        c, s = np.cos(b.yaw), np.sin(b.yaw)
        dx, dz = x - b.centre[0], z - b.centre[2]
        u, v = dx * c - dz * s, dx * s + dz * c
        if abs(u) < b.size[0] / 2 + margin and abs(v) < b.size[2] / 2 + margin:
            out.append(i)
    return out


def test_the_start_spot_is_on_the_floor_clear_of_furniture(trained_scene, tmp_path):
    """The room's training cameras listed from view 3 on: view 3 was taken over the sofa, so the viewer starts
    under the next camera with floor beneath it."""
    scene = tmp_path / "scene"
    shutil.copytree(trained_scene, scene)
    meta = json.loads((scene / "transforms.json").read_text())
    meta["frames"] = meta["frames"][3:] + meta["frames"][:3]
    (scene / "transforms.json").write_text(json.dumps(meta))
    field = checkpoint.load(scene / "model.pt")[0]
    assert inside_furniture(*np.asarray(meta["frames"][0]["transform_matrix"])[[0, 2], 3]) != []
    start = start_view(scene, field)
    x, y, z = start["position"]
    assert inside_furniture(x, z) == [], f"the viewer starts inside furniture at ({x}, {z})"
    floor = heights_below(field, read_manifest(scene), np.array([[x, y, z]]))[0]
    assert abs(floor) < 0.1, f"the floor under the start spot is at {floor:.3f} m"


def test_drop_stands_the_cube_on_the_table_top(trained_scene, example_photos, tmp_path):
    """The demo's cube: 0.5 m, dropped from 1.5 m above the table's middle, rests on the top (0.77 m)."""
    scene = tmp_path / "scene"
    shutil.copytree(trained_scene, scene)
    r = subprocess.run([sys.executable, "-m", "instantxr.renderer.cli", "asset", "add", str(scene),
                        str(example_photos / "assets" / "cube.glb"), "--translation", "0.05", "1.5", "0.05",
                        "--rotation", "0", "0.2588", "0", "0.9659", "--scale", "0.5", "--drop"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    (p,) = read_placements(scene)
    bottom = p.translation[1] - 0.25  # the cube is 1 m across, centred on its origin, at scale 0.5
    print(f"cube dropped: its bottom at {bottom:.3f} m ({r.stdout.strip()})")
    assert abs(bottom - 0.77) < 0.1, "on the table top, not in it and not floating"
