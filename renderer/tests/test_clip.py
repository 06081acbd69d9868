"""Video in: a clip's sharpest frame per stretch of time, upright, still camera skipped; then SfM on the stills."""

import json
from fractions import Fraction

import av
import numpy as np
import pytest
from PIL import Image, ImageFilter

from instantxr.renderer.artifact import ArtifactError, read_transforms
from instantxr.renderer.bench.align import camera_centre_errors
from instantxr.renderer.clip import stills
from instantxr.renderer.reconstruct import ReconstructOptions, reconstruct


def write_clip(path, frames, fps=3, rotation=0):
    """RGB frames [h, w, 3] to an H.264 mp4 (near-lossless, so sharpness survives), optionally with a display
    rotation (PyAV's degrees, counter-clockwise, as phones record portrait video)."""
    with av.open(str(path), "w") as out:
        s = out.add_stream("libx264", rate=Fraction(fps))
        s.height, s.width = frames[0].shape[:2]
        s.pix_fmt, s.options = "yuv420p", {"crf": "8", "preset": "ultrafast"}
        if rotation:
            s.set_display_rotation(rotation)
        for f in frames:
            out.mux(s.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(f), format="rgb24")))
        out.mux(s.encode())


def blurred(rgb):
    return np.asarray(Image.fromarray(rgb).filter(ImageFilter.GaussianBlur(2.5)))


def room_views(photos):
    return [np.asarray(Image.open(p).convert("RGB")) for p in sorted((photos / "images").iterdir())]


def blur_sharp_blur(views):
    return [f for v in views for f in (blurred(v), v, blurred(v))]


def test_each_stretch_gives_its_sharp_frame(example_photos, tmp_path):
    views = room_views(example_photos)[:8]
    write_clip(tmp_path / "clip.mp4", blur_sharp_blur(views))
    got = list(stills(tmp_path / "clip.mp4", 8, print))
    assert len(got) == 8
    for s, v in zip(got, views, strict=True):
        im = np.asarray(s.image, dtype=np.float32)
        sharp, soft = np.abs(im - v).mean(), np.abs(im - blurred(v)).mean()
        assert sharp < 0.5 * soft, f"still at {s.time:.2f}s: {sharp:.1f} from the sharp frame, {soft:.1f} from a blur"


def test_a_portrait_clip_comes_out_upright(example_photos, tmp_path):
    """A phone stores portrait video landscape with a display rotation; the stills are what a player shows."""
    view = room_views(example_photos)[0]
    write_clip(tmp_path / "clip.mp4", [view] * 3, rotation=90)
    (s,) = list(stills(tmp_path / "clip.mp4", 1, print))
    shown = np.rot90(view, 1)  # 90 degrees counter-clockwise
    assert s.image.size == (view.shape[0], view.shape[1])
    assert np.abs(np.asarray(s.image, dtype=np.float32) - shown).mean() < 3


def test_a_camera_standing_still_gives_one_still(example_photos, tmp_path):
    views = room_views(example_photos)[:4]
    frames = [views[0]] * 9 + [f for v in views[1:] for f in (v, v, v)]  # 3 s without moving, then 3 views
    write_clip(tmp_path / "clip.mp4", frames)
    lines = []
    got = list(stills(tmp_path / "clip.mp4", 6, lines.append))
    assert len(got) == 4 and any("stood still" in line for line in lines)


@pytest.mark.parametrize("bad", ["noise", "truncated", "audio-only"])
def test_a_file_that_is_not_a_usable_video(example_photos, tmp_path, bad):
    clip = tmp_path / "clip.mp4"
    if bad == "noise":
        clip.write_bytes(np.random.default_rng(0).integers(0, 255, 20000, dtype=np.uint8).tobytes())
        match = r"clip\.mp4: not a video"
    elif bad == "truncated":
        write_clip(clip, room_views(example_photos)[:6])
        clip.write_bytes(clip.read_bytes()[:1500])
        match = r"clip\.mp4: (not a video|cannot decode)"  # an mp4 cut short has lost its index: not a video
    else:
        with av.open(str(clip), "w") as out:
            s = out.add_stream("aac", rate=16000)
            frame = av.AudioFrame.from_ndarray(np.zeros((1, 1024), np.float32), format="fltp", layout="mono")
            frame.sample_rate = 16000
            out.mux(s.encode(frame))
            out.mux(s.encode())
        match = r"clip\.mp4: has no video stream"
    with pytest.raises(ArtifactError, match=match):
        reconstruct(clip, tmp_path / "out")
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".out.")] == []


@pytest.mark.slow
def test_the_room_filmed_reconstructs(tmp_path, capsys):
    """The room walked round as a video (each of 24 views a sharp frame between two blurred ones): 24 stills,
    sequential matching, every still registered, camera centres within 1% of the views they came from."""
    from instantxr.renderer.example import write_example

    write_example(tmp_path / "room", n_views=24, width=320, height=240)
    write_clip(tmp_path / "walk.mp4", blur_sharp_blur(room_views(tmp_path / "room")))
    m = reconstruct(tmp_path / "walk.mp4", tmp_path / "out", ReconstructOptions(stills=24))
    out = capsys.readouterr().out
    assert "video: 24 stills" in out and "sequential: a video's stills" in out
    assert m.source == "sfm" and m.extra["registered"] == 24
    est = {f.file_path.rsplit("/", 1)[-1]: f.c2w for f in read_transforms(tmp_path / "out" / "transforms.json").frames}
    truth = read_transforms(tmp_path / "room" / "transforms.json").frames
    names = sorted(est)
    err = camera_centre_errors(np.stack([est[n] for n in names]),
                               np.stack([truth[int(n[6:11])].c2w for n in names]))  # frame_00007.jpg: view 7
    print("video -> SfM camera-centre error:", json.dumps(err))
    assert err["max_relative"] < 0.01 and err["max_rotation_deg"] < 1.0


def test_stills_are_no_larger_than_the_artifact_and_no_more_than_asked(example_photos, tmp_path):
    """One still is held at a time, at the artifact's size (a 4K clip's frames never pile up in memory)."""
    views = room_views(example_photos)[:8]
    write_clip(tmp_path / "clip.mp4", blur_sharp_blur(views))
    got = list(stills(tmp_path / "clip.mp4", 3, print, max_side=80))
    assert len(got) <= 3 and all(max(s.image.size) <= 80 for s in got)
