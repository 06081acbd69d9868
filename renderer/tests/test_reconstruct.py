"""Photos -> poses: given poses are imported, SfM recovers the built-in room, bad photo sets fail clearly."""

import json
import re
import shutil

import numpy as np
import pytest
import torch
from PIL import Image

from instantxr.renderer.artifact import ArtifactError, read_manifest, read_transforms
from instantxr.renderer.bench.align import camera_centre_errors
from instantxr.renderer.reconstruct import ReconstructOptions, reconstruct


def by_name(poses):
    return {f.file_path.rsplit("/", 1)[-1]: f for f in poses.frames}


def test_given_poses_skip_sfm_and_keep_splits(example_photos, example_scene):
    m = read_manifest(example_scene)
    assert m.source == "given-poses"
    gt, got = by_name(read_transforms(example_photos / "transforms.json")), by_name(
        read_transforms(example_scene / "transforms.json"))
    assert gt.keys() == got.keys()
    for name, f in got.items():
        np.testing.assert_allclose(f.c2w, gt[name].c2w)
        assert f.split == gt[name].split
    np.testing.assert_allclose(m.scene_from_xr, np.eye(4))  # the room is in metres, floor at y = 0


def test_unchanged_inputs_are_not_reprocessed(example_photos, example_scene, capsys):
    before = (example_scene / "scene.json").stat().st_mtime_ns
    reconstruct(example_photos, example_scene)
    assert "skipped" in capsys.readouterr().out
    assert (example_scene / "scene.json").stat().st_mtime_ns == before


@pytest.mark.slow
def test_sfm_recovers_the_room_within_one_percent(tmp_path):
    from instantxr.renderer.example import write_example

    photos = tmp_path / "photos"
    write_example(photos, n_views=24, width=320, height=240)
    out = tmp_path / "scene"
    m = reconstruct(photos, out, ReconstructOptions(force_sfm=True, camera_height=1.5))  # the true median
    assert m.source == "sfm" and m.extra["registered"] == 24
    gt, est = by_name(read_transforms(photos / "transforms.json")), by_name(read_transforms(out / "transforms.json"))
    names = sorted(est)
    err = camera_centre_errors(np.stack([est[n].c2w for n in names]), np.stack([gt[n].c2w for n in names]))
    print("SfM camera-centre error:", json.dumps(err))
    assert err["max_relative"] < 0.01
    assert err["max_rotation_deg"] < 1.0
    assert m.extra["mean_reprojection_error_px"] < 1.0
    # normalised: mean camera up is +y, every camera inside the box
    c2w = np.stack([f.c2w for f in est.values()])
    assert c2w[:, :3, 1].mean(0)[1] > 0.9
    assert ((c2w[:, :3, 3] > m.aabb[0]) & (c2w[:, :3, 3] < m.aabb[1])).all()
    # in the headset's world: metres, the floor at y = 0 (the room's poses are in metres, floor at 0)
    xr_from_scene = np.linalg.inv(m.scene_from_xr)
    est_xr = np.stack([xr_from_scene[:3, :3] @ est[n].c2w[:3, 3] + xr_from_scene[:3, 3] for n in names])
    gt_xyz = np.stack([gt[n].c2w[:3, 3] for n in names])
    print("camera heights, SfM in XR against truth (m):", np.c_[est_xr[:, 1], gt_xyz[:, 1]].round(3).tolist())
    assert np.abs(est_xr[:, 1] - gt_xyz[:, 1]).max() < 0.03, "the floor is at y = 0 within 3 cm"
    d_est, d_gt = (np.linalg.norm(a[:, None] - a[None], axis=-1) for a in (est_xr, gt_xyz))
    assert np.abs(d_est - d_gt).max() < 0.03, "distances are in metres"
    # the table top (0.77 m) is the densest horizontal layer of sparse points between 0.5 and 1 m
    import pycolmap

    pts = np.array([p.xyz for p in pycolmap.Reconstruction(out / "sparse").points3D.values()])
    w = np.asarray(m.extra["world_from_sfm"])
    pts_xr = (pts @ w[:3, :3].T + w[:3, 3]) @ xr_from_scene[:3, :3].T + xr_from_scene[:3, 3]
    hist, edges = np.histogram(pts_xr[:, 1], np.arange(0.5, 1.0, 0.01))
    top = edges[hist.argmax()] + 0.005
    assert abs(top - 0.77) < 0.05 * 0.77, f"the table top at {top:.3f} m"


@pytest.mark.slow
def test_photos_incremental_mapping_leaves_out_go_to_the_global_mapper(tmp_path, capsys):
    """Two photos of noise among the room's: incremental mapping leaves them out, so the global mapper runs
    too; neither can place noise, the better model is kept and the two are named with the reason."""
    from instantxr.renderer.example import write_example

    photos = tmp_path / "photos"
    write_example(photos, n_views=12, width=320, height=240)
    (photos / "transforms.json").unlink()
    rng = np.random.default_rng(1)
    for name in ("noise_a.png", "noise_b.png"):
        Image.fromarray(rng.integers(0, 255, (240, 320, 3), dtype=np.uint8)).save(photos / "images" / name)
    m = reconstruct(photos, tmp_path / "out")
    out = capsys.readouterr().out
    assert "mapping (incremental): 12/14" in out and "mapping (global): 12/14" in out
    assert m.extra["registered"] == 12 and sorted(m.extra["not_registered"]) == ["noise_a.png", "noise_b.png"]
    assert "noise_a.png (" in out and "matched with 0 photos" in out
    assert (tmp_path / "out" / "sparse" / "images.bin").is_file()  # the model, for COLMAP


@pytest.mark.slow
def test_the_global_mapper_alone_recovers_the_room(tmp_path):
    from instantxr.renderer.example import write_example

    photos = tmp_path / "photos"
    write_example(photos, n_views=16, width=320, height=240)
    m = reconstruct(photos, tmp_path / "out", ReconstructOptions(force_sfm=True, mapper="global"))
    assert m.extra["mapper"] == "global" and m.extra["registered"] == 16
    gt = by_name(read_transforms(photos / "transforms.json"))
    est = by_name(read_transforms(tmp_path / "out" / "transforms.json"))
    names = sorted(est)
    err = camera_centre_errors(np.stack([est[n].c2w for n in names]), np.stack([gt[n].c2w for n in names]))
    assert err["max_relative"] < 0.01 and err["max_rotation_deg"] < 1.0


@pytest.mark.slow
def test_retrieval_matching_registers_a_set_whose_names_say_nothing(tmp_path, capsys, monkeypatch):
    """Each photo matched only with the 8 that look most like it, found through visual words learned from the
    set's own features (above 150 photos this is the default): the room under shuffled names registers whole
    and within 1%, from fewer pairs than exhaustive matching's 276."""
    from instantxr.renderer import features
    from instantxr.renderer.bench.sfm import room_shuffled

    monkeypatch.setattr(features, "RETRIEVED", 8)
    made = room_shuffled(tmp_path, n=24)
    photos, truth = made["photos"], by_name(read_transforms(made["truth"]))
    m = reconstruct(photos, tmp_path / "out", ReconstructOptions(matching="retrieval"))
    out = capsys.readouterr().out
    assert "the 8 that look most like it (retrieval)" in out and "visual words" in out
    pairs = int(re.search(r"matching: (\d+) pairs matched", out).group(1))
    assert pairs <= 24 * 8 < 24 * 23 // 2
    assert m.extra["registered"] == 24
    est = by_name(read_transforms(tmp_path / "out" / "transforms.json"))
    names = sorted(est)
    err = camera_centre_errors(np.stack([est[n].c2w for n in names]), np.stack([truth[n].c2w for n in names]))
    assert err["max_relative"] < 0.01 and err["max_rotation_deg"] < 1.0


@pytest.mark.slow
def test_given_poses_in_a_frame_of_their_own_are_put_on_the_floor_in_metres(tmp_path, capsys):
    """The room's poses as instant-ngp or NeRF would give them: z up, scaled by 0.37, moved. Told the camera
    height, reconstruct triangulates points from the poses, finds the floor and the scale: in the headset's
    world the cameras stand at their true heights within 3 cm and their distances are metres within 3 cm.
    Told nothing, the poses' own frame is kept and the log says how to change that."""
    from instantxr.renderer.example import write_example

    photos = tmp_path / "photos"
    write_example(photos, n_views=24, width=320, height=240)
    meta = json.loads((photos / "transforms.json").read_text())
    gt = {f["file_path"]: np.array(f["transform_matrix"]) for f in meta["frames"]}
    foreign = np.diag([0.37, 0.37, 0.37, 1.0]) @ np.array(  # y up -> z up, then scaled and moved
        [[1, 0, 0, 0.4], [0, 0, -1, -1.1], [0, 1, 0, 2.0], [0, 0, 0, 1]], dtype=float)
    for f in meta["frames"]:
        c2w = foreign @ gt[f["file_path"]]
        c2w[:3, :3] /= 0.37  # a rotation again: the scale goes into the positions only
        f["transform_matrix"] = c2w.tolist()
    (photos / "transforms.json").write_text(json.dumps(meta))

    m = reconstruct(photos, tmp_path / "kept")
    assert "their frame is kept" in capsys.readouterr().out
    np.testing.assert_allclose(m.scene_from_xr, np.eye(4))

    heights = [c[1, 3] for c in gt.values()]
    m = reconstruct(photos, tmp_path / "out", ReconstructOptions(camera_height=float(np.median(heights))))
    out = capsys.readouterr().out
    assert "triangulated from the given poses" in out and "floor:" in out
    assert (tmp_path / "out" / "sparse" / "points3D.bin").is_file()  # the points, for COLMAP
    est = read_transforms(tmp_path / "out" / "transforms.json")
    xr_from_scene = np.linalg.inv(m.scene_from_xr)
    est_xr = np.stack([xr_from_scene[:3, :3] @ f.c2w[:3, 3] + xr_from_scene[:3, 3] for f in est.frames])
    true = np.stack([gt[f.file_path][:3, 3] for f in est.frames])
    assert np.abs(est_xr[:, 1] - true[:, 1]).max() < 0.03, "the floor is at y = 0 within 3 cm"
    d_est, d_gt = (np.linalg.norm(a[:, None] - a[None], axis=-1) for a in (est_xr, true))
    assert np.abs(d_est - d_gt).max() < 0.03, "distances are in metres"


@pytest.mark.slow
@pytest.mark.dataset
def test_sceaux_castle_registers(tmp_path, dataset):
    m = reconstruct(dataset("sceaux_castle"), tmp_path / "sceaux", ReconstructOptions(max_side=1024))
    print(f"sceaux: {m.extra['registered']}/{m.extra['photos']} registered, "
          f"mean reprojection error {m.extra['mean_reprojection_error_px']:.3f} px")
    assert m.extra["registered"] >= 9
    assert m.extra["mean_reprojection_error_px"] < 1.5


# -- bad photo sets: a clear error, and nothing written --------------------------------
def write_pngs(folder, n, size=(64, 48)):
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    for i in range(n):
        Image.fromarray(rng.integers(0, 255, (size[1], size[0], 3), dtype=np.uint8)).save(folder / f"{i}.png")


def expect_error(photos, out, match):
    with pytest.raises(ArtifactError, match=match):
        reconstruct(photos, out)
    assert not out.exists() or not any(out.iterdir())
    assert not [p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.")]  # no temp left behind


def test_empty_folder(tmp_path):
    (tmp_path / "photos").mkdir()
    expect_error(tmp_path / "photos", tmp_path / "out", "no photos")


def test_non_image_files(tmp_path):
    (tmp_path / "photos").mkdir()
    (tmp_path / "photos" / "notes.txt").write_text("hello")
    expect_error(tmp_path / "photos", tmp_path / "out", r"no photos.*notes\.txt")


def test_one_image(tmp_path):
    write_pngs(tmp_path / "photos", 1)
    expect_error(tmp_path / "photos", tmp_path / "out", "at least 3")


def test_corrupt_jpeg(tmp_path):
    write_pngs(tmp_path / "photos", 3)
    good = tmp_path / "photos" / "x.jpg"
    Image.new("RGB", (64, 48), (10, 20, 30)).save(good)
    good.write_bytes(good.read_bytes()[:200])  # truncated
    expect_error(tmp_path / "photos", tmp_path / "out", r"x\.jpg.*not a readable image")


@pytest.mark.slow
def test_portrait_landscape_and_cropped_photos_each_get_their_camera(tmp_path, capsys):
    """Before: "photos differ in size; one camera per photo set is supported". The room's 24 views with every
    4th turned to portrait (its pixels, as a phone held upright stores them) and every 6th cropped square:
    three cameras, every photo registered, each frame with the camera of its own size, poses within 1%."""
    from instantxr.renderer.example import write_example
    from instantxr.renderer.nerf.data import load_views

    photos = tmp_path / "photos"
    write_example(photos, n_views=24, width=320, height=240)
    for i, p in enumerate(sorted((photos / "images").iterdir())):
        im = Image.open(p)
        if i % 4 == 3:
            im.transpose(Image.Transpose.ROTATE_270).save(p)
        elif i % 6 == 5:
            im.crop((40, 0, 280, 240)).save(p)
    m = reconstruct(photos, tmp_path / "out", ReconstructOptions(force_sfm=True))
    assert "cameras: 3 (" in capsys.readouterr().out
    assert m.extra["registered"] == 24
    est = by_name(read_transforms(tmp_path / "out" / "transforms.json"))
    poses = read_transforms(tmp_path / "out" / "transforms.json")
    for name, f in est.items():
        k, (w, h) = poses.camera(f), Image.open(photos / "images" / name).size
        assert abs(k.w / k.h - w / h) < 0.02, f"{name}: camera {k.w}x{k.h} for a {w}x{h} photo"
        with Image.open(tmp_path / "out" / f.file_path) as im:
            assert im.size == (k.w, k.h)
    gt = by_name(read_transforms(photos / "transforms.json"))
    names = sorted(est)
    err = camera_centre_errors(np.stack([est[n].c2w for n in names]), np.stack([gt[n].c2w for n in names]))
    print("mixed cameras, camera-centre error:", json.dumps(err))
    assert err["max_relative"] < 0.01
    views = load_views(tmp_path / "out", "train")  # training reads each photo at its own size
    assert len({(k.w, k.h) for k in views.cameras}) == 3
    assert views.pixels.shape[0] == sum(k.w * k.h for k in views.cameras)


def test_too_few_registered_says_which(tmp_path):
    write_pngs(tmp_path / "photos", 4)  # noise: nothing matches
    with pytest.raises(ArtifactError, match=r"only 0 of 4 photos registered; not registered: 0.png "
                                            r"\(\d+ features, matched with 0 photos\), 1.png"):
        reconstruct(tmp_path / "photos", tmp_path / "out", ReconstructOptions(force_sfm=True))


@pytest.mark.parametrize("bad", [
    [[float("nan")] * 4] * 4,
    [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]],  # scaled: not rigid
    [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, -1, 0], [0, 0, 0, 1]],  # a reflection
    [[1, 0, 0], [0, 1, 0]],
])
def test_transforms_with_bad_matrices(example_photos, tmp_path, bad):
    photos = tmp_path / "photos"
    shutil.copytree(example_photos, photos)
    meta = json.loads((photos / "transforms.json").read_text())
    meta["frames"][3]["transform_matrix"] = bad
    (photos / "transforms.json").write_text(json.dumps(meta))
    expect_error(photos, tmp_path / "out", "frame 3")


def test_failed_rerun_keeps_the_old_artifact(example_photos, tmp_path):
    photos = tmp_path / "photos"
    shutil.copytree(example_photos, photos)
    out = tmp_path / "out"
    reconstruct(photos, out)
    before = (out / "transforms.json").read_text()
    meta = json.loads(before)
    meta["frames"][0]["transform_matrix"][0][0] = float("nan")
    (photos / "transforms.json").write_text(json.dumps(meta))
    with pytest.raises(ArtifactError):
        reconstruct(photos, out)
    assert (out / "transforms.json").read_text() == before
    assert read_manifest(out).source == "given-poses"


def test_unknown_artifact_version(example_scene, tmp_path):
    scene = tmp_path / "scene"
    shutil.copytree(example_scene, scene)
    meta = json.loads((scene / "scene.json").read_text())
    meta["version"] = 99
    (scene / "scene.json").write_text(json.dumps(meta))
    with pytest.raises(ArtifactError, match="version 99 is not supported"):
        read_manifest(scene)


@pytest.mark.parametrize("path", ["../outside.png", "/etc/hostname", "images/../../outside.png"])
def test_a_given_pose_set_cannot_name_files_outside_itself(example_photos, tmp_path, path):
    """Before: a file_path with ../ or an absolute path copied a file from outside the set into the artifact."""
    photos = tmp_path / "photos"
    shutil.copytree(example_photos, photos)
    shutil.copyfile(next((photos / "images").iterdir()), tmp_path / "outside.png")
    meta = json.loads((photos / "transforms.json").read_text())
    meta["frames"][2]["file_path"] = path
    (photos / "transforms.json").write_text(json.dumps(meta))
    expect_error(photos, tmp_path / "out", "outside the photo set")


@pytest.mark.parametrize("bad", ["mixed", "one-byte", "bomb"])
def test_given_pose_photos_that_cannot_be_used(example_photos, tmp_path, bad, monkeypatch):
    """Before: a photo of another shape than its camera was imported with wrong intrinsics; a 1-byte JPEG and a
    decompression bomb were tracebacks."""
    photos = tmp_path / "photos"
    shutil.copytree(example_photos, photos)
    victim = sorted((photos / "images").iterdir())[4]
    if bad == "mixed":
        Image.open(victim).resize((100, 90)).save(victim)
        expect_error(photos, tmp_path / "out", "the photo is 100x90 but its camera is 160x120")
    elif bad == "one-byte":
        victim.write_bytes(b"\xff")
        expect_error(photos, tmp_path / "out", "not a readable image")
    else:
        monkeypatch.setattr(Image, "MAX_IMAGE_PIXELS", 1000)  # the example's 320x240 counts as a bomb now
        expect_error(photos, tmp_path / "out", "not a readable image")


def test_a_transforms_json_without_splits_holds_every_8th_photo_out(example_photos, tmp_path):
    """Before: a single transforms.json held nothing out and `train` refused it ("no val views")."""
    photos = tmp_path / "photos"
    shutil.copytree(example_photos, photos)
    meta = json.loads((photos / "transforms.json").read_text())
    for f in meta["frames"]:
        f.pop("split", None)
    (photos / "transforms.json").write_text(json.dumps(meta))
    reconstruct(photos, tmp_path / "out")
    splits = [f.split for f in read_transforms(tmp_path / "out" / "transforms.json").frames]
    assert splits == ["test" if i % 8 == 7 else "train" for i in range(len(splits))] and "test" in splits


def test_frames_without_photos_are_skipped_and_named(example_photos, tmp_path, capsys):
    """instant-ngp's own fox lists 67 frames and ships 50: those that exist are imported, the rest named."""
    photos = tmp_path / "photos"
    shutil.copytree(example_photos, photos)
    gone = sorted((photos / "images").iterdir())[3:5]
    for p in gone:
        p.unlink()
    m = reconstruct(photos, tmp_path / "out")
    out = capsys.readouterr().out
    assert f"2 of {m.extra['photos']} frames have no photo" in out and gone[0].name in out
    assert m.extra["registered"] == m.extra["photos"] - 2 and len(m.extra["missing"]) == 2
    for p in (photos / "images").iterdir():
        p.unlink()
    expect_error(photos, tmp_path / "none", "0 posed photo")  # the room's transforms give w and h


@pytest.mark.dataset
def test_fox_imports_with_its_distortion_removed(tmp_path, dataset, capsys):
    m = reconstruct(dataset("fox"), tmp_path / "fox", ReconstructOptions(max_side=400))
    out = capsys.readouterr().out
    assert m.extra["registered"] == 50 and len(m.extra["missing"]) == 17 and "17 of 67" in out
    k = read_transforms(tmp_path / "fox" / "transforms.json").intrinsics
    assert "lens distortion removed" in out and (k.w, k.h) != (225, 400)  # pinhole, cropped to valid pixels
    with Image.open(next((tmp_path / "fox" / "images").iterdir())) as im:
        assert im.size == (k.w, k.h)
    assert m.aabb[1][0] - m.aabb[0][0] > 10  # aabb_scale 4: the room around the fox is inside the box


def test_undistortion_maps_each_pinhole_pixel_to_where_the_lens_put_it():
    """The pinhole photo at (u, v) shows what the distorted photo shows where the lens maps that ray."""
    import pycolmap

    from instantxr.renderer.camera import Intrinsics
    from instantxr.renderer.lens import Undistorter

    k = Intrinsics(300.0, 310.0, 161.0, 118.0, 320, 240)
    coeffs = {"k1": -0.2, "k2": 0.05, "p1": 0.001, "p2": -0.002}
    lens = Undistorter(k, coeffs, None, "test")
    yy, xx = np.mgrid[0:240, 0:320].astype(np.float64)
    smooth = np.stack([128 + 100 * np.sin(xx / 23), 128 + 100 * np.cos(yy / 19), 128 + 60 * np.sin((xx + yy) / 31)], -1)
    out = lens(smooth.round().astype(np.uint8)).astype(np.float64)
    p = lens.intrinsics
    assert out.shape == (p.h, p.w, 3)
    rng = np.random.default_rng(0)
    u, v = rng.integers(10, p.w - 10, 200) + 0.5, rng.integers(10, p.h - 10, 200) + 0.5  # pixel centres
    rays = np.stack([(u - p.cx) / p.fl_x, (v - p.cy) / p.fl_y, np.ones_like(u)], -1)
    distorted = pycolmap.Camera(model="OPENCV", width=320, height=240,
                                params=[300.0, 310.0, 161.0, 118.0, -0.2, 0.05, 0.001, -0.002])
    xy = distorted.img_from_cam(rays) - 0.5  # COLMAP's pixel centres are at +0.5
    want = np.stack([128 + 100 * np.sin(xy[:, 0] / 23), 128 + 100 * np.cos(xy[:, 1] / 19),
                     128 + 60 * np.sin((xy[:, 0] + xy[:, 1]) / 31)], -1)
    got = out[v.astype(int), u.astype(int)]
    assert np.median(np.abs(got - want)) < 2, np.median(np.abs(got - want))


def test_a_frame_with_its_own_camera_keeps_it(example_photos, tmp_path):
    """nerfstudio writes a camera per frame where photos differ. One of the room's photos turned to portrait,
    its frame given the turned camera: each of its pixels' rays is the ray of the same pixel of the original."""
    from instantxr.renderer.nerf.data import load_views

    photos = tmp_path / "photos"
    shutil.copytree(example_photos, photos)
    meta = json.loads((photos / "transforms.json").read_text())
    i = [j for j, f in enumerate(meta["frames"]) if f.get("split", "train") == "train"][2]  # not the first
    f = meta["frames"][i]
    w, h = meta["w"], meta["h"]
    src = photos / f["file_path"]
    Image.open(src).transpose(Image.Transpose.ROTATE_270).save(src)  # a quarter turn clockwise
    c2w = np.asarray(f["transform_matrix"])
    f["transform_matrix"] = np.c_[c2w[:, 1], -c2w[:, 0], c2w[:, 2], c2w[:, 3]].tolist()  # x' = up, y' = left
    f.update(fl_x=meta["fl_y"], fl_y=meta["fl_x"], cx=h - meta["cy"], cy=meta["cx"], w=h, h=w)
    (photos / "transforms.json").write_text(json.dumps(meta))
    reconstruct(photos, tmp_path / "out")
    poses = read_transforms(tmp_path / "out" / "transforms.json")
    turned = poses.frames[i]
    assert turned.k is not None and (turned.k.w, turned.k.h) == (h, w)
    assert all(g.k is None for g in poses.frames if g is not turned)
    views = load_views(tmp_path / "out", "train")
    j = views.names.index(turned.file_path)
    orig = load_views(example_photos, "train")
    start = int(views.start[j])
    u, v = np.meshgrid(np.arange(h), np.arange(w))  # every pixel of the turned photo, rows first
    idx = torch.from_numpy(start + (v * h + u).ravel())
    o, d, px = views.rays(idx)
    o2, d2, px2 = orig.rays(torch.from_numpy(int(orig.start[j]) + ((h - 1 - u) * w + v).ravel()))  # at (v, h-1-u)
    torch.testing.assert_close(d, d2, atol=1e-5, rtol=0)
    torch.testing.assert_close(o, o2)
    assert torch.equal(px, px2)


# -- poses from other tools: a COLMAP model, LLFF's poses_bounds.npy -----------------------
def room_points(photos, poses, step=8):
    """World points of the room from its depth maps (every step-th pixel of every 4th view)."""
    from instantxr.renderer.camera import camera_directions

    k, pts = poses.intrinsics, []
    for f in poses.frames[::4]:
        d = np.load(photos / "depth" / (f.file_path.rsplit("/", 1)[-1][:-4] + ".npy"))[::step, ::step]
        dirs = camera_directions(k)[::step, ::step]
        cam = (dirs * d[..., None]).reshape(-1, 3)
        pts.append(cam @ f.c2w[:3, :3].T + f.c2w[:3, 3])
    return np.concatenate(pts)


def write_colmap(photos, folder, text=False):
    """The room as a COLMAP project: images/ and sparse/0 with its true poses and points from its depth."""
    import pycolmap

    poses = read_transforms(photos / "transforms.json")
    k = poses.intrinsics
    rec = pycolmap.Reconstruction()
    rec.add_camera_with_trivial_rig(pycolmap.Camera(model="PINHOLE", width=k.w, height=k.h, camera_id=1,
                                                    params=[k.fl_x, k.fl_y, k.cx, k.cy]))
    for i, f in enumerate(poses.frames, 1):
        c2w = f.c2w.copy()
        c2w[:3, 1:3] *= -1  # OpenGL camera axes -> OpenCV's
        img = pycolmap.Image(name=f.file_path.rsplit("/", 1)[-1], camera_id=1, image_id=i)
        rec.add_image_with_trivial_frame(img, pycolmap.Rigid3d(np.linalg.inv(c2w)[:3, :4]))
    for p in room_points(photos, poses):
        rec.add_point3D(p, pycolmap.Track())
    (folder / "sparse" / "0").mkdir(parents=True)
    (rec.write_text if text else rec.write)(folder / "sparse" / "0")
    shutil.copytree(photos / "images", folder / "images")


@pytest.mark.parametrize("text", [False, True])
def test_a_colmap_model_is_imported_and_put_on_its_floor(example_photos, tmp_path, text, capsys):
    write_colmap(example_photos, tmp_path / "project", text)
    m = reconstruct(tmp_path / "project", tmp_path / "out", ReconstructOptions(camera_height=1.5))
    assert "COLMAP model" in capsys.readouterr().out and m.extra["registered"] == 24
    gt, est = by_name(read_transforms(example_photos / "transforms.json")), by_name(
        read_transforms(tmp_path / "out" / "transforms.json"))
    names = sorted(gt)
    err = camera_centre_errors(np.stack([est[n].c2w for n in names]), np.stack([gt[n].c2w for n in names]))
    assert err["max_relative"] < 1e-4 and err["max_rotation_deg"] < 0.01
    xr_from_scene = np.linalg.inv(m.scene_from_xr)
    heights = np.array([(xr_from_scene[:3, :3] @ est[n].c2w[:3, 3] + xr_from_scene[:3, 3])[1] for n in names])
    assert np.abs(heights - [gt[n].c2w[1, 3] for n in names]).max() < 0.03, "floor at y = 0, metres"
    assert (tmp_path / "out" / "sparse" / "images.bin").is_file()


def test_a_colmap_model_with_missing_photos_or_bad_files(example_photos, tmp_path, capsys):
    write_colmap(example_photos, tmp_path / "project")
    gone = sorted((tmp_path / "project" / "images").iterdir())[:2]
    for p in gone:
        p.unlink()
    m = reconstruct(tmp_path / "project", tmp_path / "out")
    assert m.extra["registered"] == 22 and "2 of 24 photos of the model are missing" in capsys.readouterr().out
    (tmp_path / "project" / "sparse" / "0" / "images.bin").write_bytes(b"\x07" * 100)
    expect_error(tmp_path / "project", tmp_path / "bad", "claim more than the file holds")
    import struct  # one image whose 2D points number 1e8, in 86 bytes: pycolmap allocated until memory ran out

    one = struct.pack("<QI7dI", 1, 1, 1, 0, 0, 0, 0, 0, 0, 1) + b"a.png\0" + struct.pack("<Q", 10**8)
    (tmp_path / "project" / "sparse" / "0" / "images.bin").write_bytes(one)
    expect_error(tmp_path / "project", tmp_path / "bad", "claim more than the file holds")


def test_a_colmap_image_name_cannot_reach_outside_the_photos(example_photos, tmp_path):
    """Before: an absolute name inside images/ made the photo its own copy's destination (overwritten)."""
    import pycolmap

    write_colmap(example_photos, tmp_path / "project")
    model = tmp_path / "project" / "sparse" / "0"
    rec = pycolmap.Reconstruction(model)
    victim = tmp_path / "project" / "images" / "view_000.png"
    before = victim.read_bytes()
    rec.images[1].name = str(victim)
    rec.write(model)
    expect_error(tmp_path / "project", tmp_path / "out", "points outside")
    assert victim.read_bytes() == before


def write_llff(photos, folder):
    """The room as LLFF writes it: poses_bounds.npy ([R | centre | h w f] in its down-right-back axes, near,
    far) beside images/."""
    poses = read_transforms(photos / "transforms.json")
    k, rows = poses.intrinsics, []
    for f in poses.frames:
        depth = np.load(photos / "depth" / (f.file_path.rsplit("/", 1)[-1][:-4] + ".npy"))
        right, up, back = f.c2w[:3, 0], f.c2w[:3, 1], f.c2w[:3, 2]
        m = np.c_[-up, right, back, f.c2w[:3, 3], [k.h, k.w, k.fl_x]]  # LLFF's columns: down, right, back
        rows.append(np.r_[m.ravel(), depth.min(), depth.max()])
    folder.mkdir()
    np.save(folder / "poses_bounds.npy", np.array(rows))
    shutil.copytree(photos / "images", folder / "images")


def test_llff_poses_bounds_are_imported(example_photos, tmp_path):
    write_llff(example_photos, tmp_path / "llff")
    m = reconstruct(tmp_path / "llff", tmp_path / "out")
    gt = by_name(read_transforms(example_photos / "transforms.json"))
    got = read_transforms(tmp_path / "out" / "transforms.json")
    for f in got.frames:
        np.testing.assert_allclose(f.c2w, gt[f.file_path.rsplit("/", 1)[-1]].c2w, atol=1e-9)
    k = got.intrinsics
    assert (k.w, k.h) == (160, 120) and sum(f.split == "test" for f in got.frames) == 3
    room = np.array([[-3.0, 0.0, -2.5], [3.0, 2.8, 2.5]])  # the example room's walls, roughly
    assert (m.aabb[0] < room[0] + 0.3).all() and (m.aabb[1] > room[1] - 0.3).all()


@pytest.mark.parametrize("bad", ["shape", "nan", "count", "pickle", "focal", "bounds"])
def test_llff_files_that_cannot_be_used(example_photos, tmp_path, bad):
    write_llff(example_photos, tmp_path / "llff")
    arr = np.load(tmp_path / "llff" / "poses_bounds.npy")
    if bad == "shape":
        np.save(tmp_path / "llff" / "poses_bounds.npy", arr[:, :15])
        match = "LLFF's is"
    elif bad == "nan":
        arr[3, 4] = np.nan
        np.save(tmp_path / "llff" / "poses_bounds.npy", arr)
        match = "NaN or inf"
    elif bad == "count":
        next((tmp_path / "llff" / "images").iterdir()).unlink()
        match = "24 poses for 23 photos"
    elif bad == "pickle":
        np.save(tmp_path / "llff" / "poses_bounds.npy", np.array([{"x": 1}], dtype=object), allow_pickle=True)
        match = "not a numpy array file"
    else:
        arr[5, 14 if bad == "focal" else 16] = 0.0 if bad == "focal" else 1e300
        np.save(tmp_path / "llff" / "poses_bounds.npy", arr)
        match = "row 5: height"
    expect_error(tmp_path / "llff", tmp_path / "out", match)


def test_copies_of_one_photo_are_named_and_left_out(example_photos, tmp_path, capsys):
    """Before: a set of copies went to SfM, which cannot place views without a baseline ("0 of 6 registered")."""
    photos = tmp_path / "photos"
    photos.mkdir()
    first = sorted((example_photos / "images").iterdir())[0]
    for i in range(6):
        Image.open(first).save(photos / f"copy_{i}.jpg", quality=90 - 5 * i)  # re-encoded: not byte-identical
    expect_error(photos, tmp_path / "out", r"6 photos but 1 distinct picture\(s\) \(copy_1.jpg = copy_0.jpg")
    from instantxr.renderer.reconstruct import list_photos

    for p in sorted((example_photos / "images").iterdir())[1:4]:
        shutil.copy(p, photos / p.name)
    kept = list_photos(photos)
    assert [p.name for p in kept] == ["copy_0.jpg", "view_001.png", "view_002.png", "view_003.png"]
    assert "5 photo(s) are copies of another and are left out" in capsys.readouterr().out


def test_photos_of_a_blank_wall_fail_naming_them(tmp_path):
    photos = tmp_path / "photos"
    photos.mkdir()
    rng = np.random.default_rng(0)
    for i in range(5):  # a plain wall, a little lighter each time, with sensor noise: distinct, but no texture
        wall = np.full((240, 320, 3), 150 + 8 * i, np.float32) + rng.normal(0, 1.0, (240, 320, 3))
        Image.fromarray(wall.clip(0, 255).astype(np.uint8)).save(photos / f"wall_{i}.png")
    with pytest.raises(ArtifactError, match=r"only 0 of 5 photos registered; not registered: wall_0.png \(\d+ "
                                            r"features, matched with 0 photos\).*\(photos need overlap and texture\)"):
        reconstruct(photos, tmp_path / "out")
