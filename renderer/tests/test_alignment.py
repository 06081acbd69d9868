"""Floor and scale of an SfM scene (renderer/alignment.py) on point sets with a known answer."""

import numpy as np

from instantxr.renderer.alignment import align, find_floor
from instantxr.renderer.camera import look_at


def room_points(rng, tilt_deg=0.0, table_share=2.0):
    """A floor at y = 0 (n points), a table top at 0.77 (table_share * n points, denser), walls, all turned
    by tilt_deg about x (gravity is off by that much from the cameras' mean up)."""
    n = 600
    floor = np.c_[rng.uniform(-2, 2, n), np.zeros(n), rng.uniform(-2, 2, n)]
    m = int(table_share * n)
    table = np.c_[rng.uniform(-0.7, 0.7, m), np.full(m, 0.77), rng.uniform(-0.4, 0.4, m)]
    wall = np.c_[rng.uniform(-2, 2, 400), rng.uniform(0, 2.5, 400), np.full(400, -2.0)]
    pts = np.r_[floor, table, wall] + rng.normal(0, 0.002, (n + m + 400, 3))
    a = np.radians(tilt_deg)
    rot = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    cams = np.stack([look_at((1.8 * np.cos(t), 1.5, 1.8 * np.sin(t)), (0, 0.7, 0)) for t in np.linspace(0, 6, 12)])
    cams[:, :3, :] = rot @ cams[:, :3, :]
    return pts @ rot.T, cams, rot


def _scaled(cams, units):
    """The same cameras in a scene `units` times larger."""
    out = cams.copy()
    out[:, :3, 3] *= units
    return out


def test_the_floor_is_the_lowest_plane_not_the_densest():
    pts, cams, rot = room_points(np.random.default_rng(0))
    f = find_floor(pts, cams[:, :3, 3])
    assert abs(f.offset) < 0.01 and f.normal[1] > 0.9999


def test_a_floor_tilted_from_the_cameras_up_is_found_and_levelled():
    pts, cams, rot = room_points(np.random.default_rng(1), tilt_deg=6.0)
    f = find_floor(pts, cams[:, :3, 3])
    assert abs(f.tilt_deg - 6.0) < 0.3 and np.allclose(f.normal, rot @ [0, 1, 0], atol=5e-3)


def test_scale_and_origin_from_the_camera_height():
    pts, cams, _ = room_points(np.random.default_rng(2))
    units = 1 / 0.37  # the scene in arbitrary units: 1 m = 2.7 units
    logged = []
    m, basis = align(pts * units, _scaled(cams, units), 1.5, logged.append)
    xr_from_scene = np.linalg.inv(m)
    cam_xr = cams[:, :3, 3] * units @ xr_from_scene[:3, :3].T + xr_from_scene[:3, 3]
    assert np.allclose(cam_xr[:, 1], 1.5, atol=0.01)
    assert np.allclose(cam_xr[0, [0, 2]], 0, atol=1e-6), "the XR origin is on the floor under the first camera"
    assert "given 1.50 m" in logged[0]
    assert abs(basis["camera_height_units"] - 1.5 * units) < 0.01 * units


def test_a_correction_rescales_about_the_floor_and_moves_the_origin():
    """`instantxr align --camera-height 1.8` (the capture was higher than assumed): every camera comes out at
    1.8 m, the origin still on the floor under the first; moving the origin 1 m along +x and turning it a
    quarter turn puts the first camera 1 m in front of the new origin (at z = -1)."""
    from instantxr.renderer.alignment import Correction, corrected

    pts, cams, _ = room_points(np.random.default_rng(2))
    units = 1 / 0.37
    found, basis = align(pts * units, _scaled(cams, units), None, lambda s: None)  # assumed 1.5 m

    def in_xr(m):
        inv = np.linalg.inv(m)
        return cams[:, :3, 3] * units @ inv[:3, :3].T + inv[:3, 3]

    high = corrected(found, basis, Correction(camera_height=1.8))
    assert np.allclose(in_xr(high)[:, 1], 1.8, atol=0.012) and np.allclose(in_xr(high)[0, [0, 2]], 0, atol=1e-6)
    moved = corrected(found, basis, Correction(translation=(1.0, 0.0, 0.0), yaw_deg=90))
    before, after = in_xr(found)[0], in_xr(moved)[0]
    np.testing.assert_allclose(after, [0.0, before[1], -1.0], atol=1e-6)  # x -> -z after a quarter turn
    metric = corrected(found, basis, Correction(metres_per_unit=0.5))
    assert abs(np.cbrt(np.linalg.det(metric[:3, :3])) - 2.0) < 1e-9


def test_no_floor_under_the_cameras_leaves_the_scene_as_it_is():
    rng = np.random.default_rng(3)
    pts = np.c_[rng.uniform(-2, 2, 500), rng.uniform(2.0, 2.5, 500), rng.uniform(-2, 2, 500)]  # all above
    cams = np.stack([look_at((np.cos(t), 1.5, np.sin(t)), (0, 1.5, 0)) for t in np.linspace(0, 6, 8)])
    logged = []
    m, basis = align(pts, cams, None, logged.append)
    assert np.array_equal(m, np.eye(4)) and basis == {} and "no floor" in logged[0]


def test_the_align_command_rewrites_scene_json_alone(example_scene, tmp_path):
    """A Scene's spec.alignment runs this on the trained artifact: the scale changes, nothing is retrained, and
    a camera height cannot scale a scene with no floor found (the room's poses are given in metres)."""
    import json
    import shutil
    import subprocess
    import sys

    from instantxr.renderer.artifact import read_manifest

    scene = tmp_path / "scene"
    shutil.copytree(example_scene, scene)
    kept = {p.name: p.read_bytes() for p in scene.iterdir() if p.is_file() and p.name != "scene.json"}

    def align_cmd(*args):
        return subprocess.run([sys.executable, "-m", "instantxr.renderer.cli", "align", str(scene), *args],
                              capture_output=True, text=True)

    r = align_cmd("--metres-per-unit", "0.5", "--translation", "0", "0.05", "0")
    assert r.returncode == 0, r.stderr
    m = read_manifest(scene)
    assert abs(m.metres_to_scene - 2.0) < 1e-9 and np.allclose(m.scene_from_xr[:3, 3], [0, 0.1, 0])
    assert {p.name: p.read_bytes() for p in scene.iterdir() if p.is_file() and p.name != "scene.json"} == kept
    r = align_cmd("--camera-height", "1.6")
    assert r.returncode != 0 and "no floor was found" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert align_cmd().returncode == 0  # no correction: back to what reconstruct found
    assert np.allclose(read_manifest(scene).scene_from_xr, np.eye(4))
    assert json.loads((scene / "scene.json").read_text())["alignment_found"]["scene_from_xr"] == np.eye(4).tolist()
