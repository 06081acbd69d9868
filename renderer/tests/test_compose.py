"""Hybrid rendering on the built-in room, whose true geometry is known."""

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from instantxr.renderer.artifact import read_transforms
from instantxr.renderer.assets.placement import Placement, read_placements, write_placements
from instantxr.renderer.assets.write import example_asset
from instantxr.renderer.camera import Tile, look_at
from instantxr.renderer.compose import HybridScene, wrong_occluder_fraction
from instantxr.renderer.example import render_views

# A 0.5 m cube through the table top: its upper half stands on the table, its lower half is
# hidden under it, so the views from above see occlusion edges both ways.
ON_TABLE = dict(translation=(0.05, 0.74, 0.05), rotation=(0.0, 0.2588, 0.0, 0.9659), scale=0.5)


@pytest.fixture(scope="module")
def cube_file(tmp_path_factory):
    return example_asset(tmp_path_factory.mktemp("asset") / "cube.glb")


@pytest.fixture(scope="module")
def hybrid(trained_scene, cube_file):
    return HybridScene(trained_scene, placements=[Placement("cube", str(cube_file), **ON_TABLE)])


def views(scene, n=3):
    poses = read_transforms(scene / "transforms.json")
    return poses.intrinsics, [f.c2w for f in poses.frames[:n]]


def test_transmittance_gets_occlusion_right_more_often_than_the_depth_test(hybrid, trained_scene):
    k, cams = views(trained_scene, 6)
    _, true_depth = render_views(cams, k, supersample=1)
    errors = {"transmittance": [], "depth-test": []}
    covered = 0
    for c2w, gt in zip(cams, true_depth, strict=True):
        for mode in errors:
            f = hybrid.render(k, c2w, mode=mode)
            errors[mode].append(wrong_occluder_fraction(f, gt))
        covered += int(np.isfinite(f["asset_depth"].numpy()).sum())
    assert covered > 500, "the asset must be in view for the comparison to mean anything"
    trans, hard = np.mean(errors["transmittance"]), np.mean(errors["depth-test"])
    print(f"wrong occluder: transmittance {trans:.3f}, depth test {hard:.3f} over {covered} asset pixels")
    assert trans < hard


def test_samples_behind_the_asset_are_never_evaluated(hybrid, trained_scene):
    k, cams = views(trained_scene, 1)
    with_asset = hybrid.render(k, cams[0])
    bare = HybridScene(trained_scene, placements=[]).render(k, cams[0])
    assert with_asset["gl_pass"] and not bare["gl_pass"]
    assert with_asset["samples"] < bare["samples"]
    # Away from the asset the two frames are the same picture.
    away = ~np.isfinite(with_asset["asset_depth"].numpy())
    np.testing.assert_allclose(with_asset["rgb"].numpy()[away], bare["rgb"].numpy()[away], atol=1e-5)


def test_no_gl_pass_without_an_asset_in_view(trained_scene, cube_file):
    scene = HybridScene(trained_scene, placements=[])
    k, cams = views(trained_scene, 1)
    scene.render(k, cams[0])
    assert scene._raster is None  # no GL context was even created
    scene.add(Placement("cube", str(cube_file), **ON_TABLE))
    away = look_at((0.0, 1.5, 0.0), (0.0, 1.5, -2.5))  # facing a wall, the table behind
    assert scene.render(k, away)["gl_pass"] is False
    assert scene._raster.draw_calls == 0


def test_moving_an_asset_live(hybrid, trained_scene):
    k, cams = views(trained_scene, 1)
    before = np.isfinite(hybrid.render(k, cams[0])["asset_depth"].numpy())
    hybrid.move("cube", translation=(0.05, 1.4, 0.05))
    try:
        after = np.isfinite(hybrid.render(k, cams[0])["asset_depth"].numpy())
    finally:
        hybrid.move("cube", **ON_TABLE)
    rows_before, rows_after = np.nonzero(before)[0].mean(), np.nonzero(after)[0].mean()
    assert rows_after < rows_before - 3  # raised: higher in the image


def test_tile_is_a_crop_of_the_frame(hybrid, trained_scene):
    k, cams = views(trained_scene, 1)
    full = hybrid.render(k, cams[0])
    tile = hybrid.render(k, cams[0], tile=Tile(40, 30, 64, 48))
    np.testing.assert_allclose(tile["rgb"].numpy(), full["rgb"].numpy()[30:78, 40:104], atol=1e-5)
    np.testing.assert_allclose(tile["depth"].numpy(), full["depth"].numpy()[30:78, 40:104], rtol=1e-4)


def test_a_bad_asset_is_left_out_and_the_scene_still_renders(trained_scene, cube_file, tmp_path):
    broken = tmp_path / "broken.glb"
    broken.write_bytes(cube_file.read_bytes()[:200])
    logged = []
    scene = HybridScene(trained_scene, log=logged.append, placements=[
        Placement("good", str(cube_file), **ON_TABLE), Placement("bad", str(broken))])
    assert set(scene.assets) == {"good"} and "bad" in scene.errors
    assert "truncated" in scene.errors["bad"] and "'bad'" in logged[0]
    k, cams = views(trained_scene, 1)
    assert scene.render(k, cams[0])["gl_pass"]


def test_placements_round_trip_and_reject_nonsense(tmp_path):
    p = [Placement("a", "assets/a.glb", (1, 2, 3), (0, 0, 0, 1), 0.5)]
    write_placements(tmp_path, p)
    assert read_placements(tmp_path) == p
    from instantxr.renderer.artifact import ArtifactError

    for bad in [dict(scale=0), dict(rotation=(0, 0, 0, 0)), dict(translation=(1, float("nan"), 0)),
                dict(translation=(1, 2))]:
        with pytest.raises(ArtifactError, match="asset 'x'"):
            Placement("x", "x.glb", **bad)


def test_cli_asset_add_and_render(trained_scene, cube_file, tmp_path):
    scene = tmp_path / "scene"
    shutil.copytree(trained_scene, scene)

    def cli(*args):
        return subprocess.run([sys.executable, "-m", "instantxr.renderer.cli", *args], capture_output=True, text=True)

    broken = tmp_path / "broken.glb"
    broken.write_bytes(b"glTF" + bytes(40))
    r = cli("asset", "add", str(scene), str(broken))
    assert r.returncode == 2 and "broken.glb" in r.stderr and "Traceback" not in r.stderr
    assert not (scene / "assets.json").exists()  # nothing half-written
    r = cli("asset", "add", str(scene), str(cube_file), "--translation", *map(str, ON_TABLE["translation"]),
            "--scale", "0.5")
    assert r.returncode == 0, r.stderr
    assert [p.name for p in read_placements(scene)] == ["cube"] and (scene / "assets" / "cube.glb").is_file()
    for mode in ("transmittance", "depth-test"):
        r = cli("render", str(scene), "--view", "0", "--mode", mode, "--out", str(tmp_path / mode))
        assert r.returncode == 0 and "GL pass on" in r.stdout, r.stderr
    a, b = (np.asarray(Image.open(tmp_path / m / "rgb.png")) for m in ("transmittance", "depth-test"))
    assert a.shape == b.shape and (a != b).any()


def test_a_rewritten_alignment_and_asset_list_reach_a_running_renderer(trained_scene, cube_file, tmp_path):
    """`instantxr align` (a Scene's spec.alignment) and `asset add` rewrite scene.json and assets.json while a
    session renders: the renderer takes them up within its refresh period (an injected clock), and its frame
    is then a fresh renderer's; a scene.json that cannot be read keeps what was shown. Before, a session
    showed the old alignment and layout until its renderers restarted."""
    from instantxr.encoder import protocol as p
    from instantxr.renderer.daemon import SceneBackend

    scene = tmp_path / "scene"
    shutil.copytree(trained_scene, scene)
    now = [0.0]
    backend = SceneBackend(scene, clock=lambda: now[0])
    backend.load()
    logged = []
    backend.hybrid.log = logged.append
    k = read_transforms(scene / "transforms.json").intrinsics
    req = p.FrameRequest(index=1, eye=0, tile=(0, 0, k.w, k.h), width=k.w, height=k.h,
                         intrinsics=(k.fl_x, k.fl_y, k.cx, k.cy), c2w=look_at((0.3, 1.5, 1.8), (0.0, 0.8, 0.0)),
                         scene_time=0.0, budget_ms=100.0, pose_seq=1)

    def fresh():
        b = SceneBackend(scene)
        b.load()
        return b.render(req)[0]

    now[0] = 5.0
    before = backend.render(req)[0]
    cli = [sys.executable, "-m", "instantxr.renderer.cli"]
    subprocess.run([*cli, "align", str(scene), "--translation", "0.4", "0", "0", "--yaw", "20"], check=True)
    subprocess.run([*cli, "asset", "add", str(scene), str(cube_file), "--translation", "0.3", "0.74", "0",
                    "--scale", "0.5"], check=True, capture_output=True)
    now[0] = 5.5  # within the refresh period: not looked at yet
    assert backend.render(req)[0] == before
    now[0] = 6.0
    after = backend.render(req)[0]
    assert after != before and after == fresh()
    assert set(backend.hybrid.assets) == {"cube"} and any("taken up" in line for line in logged)

    shown = backend.hybrid.manifest.scene_from_xr.copy()
    good = json.loads((scene / "scene.json").read_text())
    bad = [("{ not json", 7.0), (json.dumps({**good, "scene_from_xr": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}), 8.0),
           (json.dumps({**good, "scene_from_xr": np.zeros((4, 4)).tolist()}), 9.0)]
    for text, t in bad:  # not JSON; a 3x3; a transform of scale 0
        (scene / "scene.json").write_text(text)
        now[0] = t
        assert backend.render(req)[0] == after
        np.testing.assert_array_equal(backend.hybrid.manifest.scene_from_xr, shown)
        assert "cannot be used" in logged[-1]
