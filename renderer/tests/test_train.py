"""Training: learns the built-in room (quality and depth against ground truth), is deterministic, resumes."""

import json
import subprocess
import sys

import numpy as np
import pytest
import torch
from PIL import Image

from instantxr.renderer.artifact import ArtifactError, read_manifest
from instantxr.renderer.nerf import checkpoint
from instantxr.renderer.nerf.data import load_views
from instantxr.renderer.nerf.evaluate import evaluate, evaluate_views
from instantxr.renderer.nerf.render import render_view
from instantxr.renderer.nerf.train import TrainConfig, Trainer

pytestmark = pytest.mark.slow
SMALL = dict(grid_warmup=8, val_every=1e9)


def test_eval_saves_truth_render_and_error_and_scores_lpips(trained_scene, tmp_path):
    """Before: eval saved the renders alone and had no LPIPS."""
    from instantxr.renderer.nerf import lpips
    from instantxr.renderer.nerf.data import gt_on_white

    res = evaluate(trained_scene, "test", limit=2, save=tmp_path / "eval")
    views = load_views(trained_scene, "test", None, 2)
    k = views.cameras[0]
    row = np.asarray(Image.open(tmp_path / "eval" / "000_truth_render_error.png"), dtype=np.float32) / 255
    render = np.asarray(Image.open(tmp_path / "eval" / "000.png"), dtype=np.float32) / 255
    assert row.shape == (k.h, 3 * k.w, 3)
    np.testing.assert_allclose(row[:, : k.w], gt_on_white(views.image(0)).numpy(), atol=1 / 255)
    np.testing.assert_allclose(row[:, k.w : 2 * k.w], render, atol=1 / 255)
    np.testing.assert_allclose(row[:, 2 * k.w :], np.clip(4 * np.abs(render - row[:, : k.w]), 0, 1), atol=5 / 255)
    if lpips.available():  # make deps installs its weights
        assert 0.0 < res["lpips"] < 0.8, res
    else:
        assert res["lpips"] is None


def test_lpips_is_zero_for_the_same_image_and_grows_with_the_error():
    from instantxr.renderer.nerf import lpips

    if not lpips.available():
        pytest.skip(f"LPIPS weights not installed at {lpips.WEIGHTS} (make deps)")
    m = lpips.LPIPS()
    g = torch.Generator().manual_seed(0)
    a = torch.rand(96, 128, 3, generator=g)
    noisy = [m(a, (a + s * torch.randn(a.shape, generator=g)).clamp(0, 1)) for s in (0.02, 0.1, 0.3)]
    assert m(a, a) == 0.0 and noisy == sorted(noisy) and noisy[0] > 0


def test_lpips_refuses_weights_that_are_not_the_pinned_ones(tmp_path):
    from instantxr.renderer.nerf import lpips

    bad = tmp_path / "alexnet.ckpt"
    bad.write_bytes(b"\x80\x03cos\nsystem\nq\x00.")  # a pickle that would call os.system
    with pytest.raises(ArtifactError, match="sha256 differs"):
        lpips.LPIPS(bad)


def test_room_is_learned(trained_scene):
    res = evaluate(trained_scene, "test")
    print("room after 1500 steps:", json.dumps(res))
    assert res["psnr"] > 24.0  # measured 25.9 dB (20.8 before the opaque prior, by hand at 1500 steps)
    assert res["ssim"] > 0.7  # measured 0.79


def test_depth_matches_ground_truth(trained_scene, example_photos):
    """Metric depth along the camera axis, compared with the room's true depth on held-out views. It was a strict
    xfail until the opaque prior: a white background showed through the walls, so few pixels were over 90%
    opaque. Since: a median error of 1.1% (printed below)."""
    field, grid, rcfg, _ = checkpoint.load(trained_scene / "model.pt")
    views = load_views(trained_scene, "test")
    scale = read_manifest(trained_scene).metres_to_scene
    errs = []
    for i, name in enumerate(views.names):
        out = render_view(field, grid, rcfg, views.cameras[i], views.c2w[i])
        gt = np.load(example_photos / "depth" / (name.rsplit("/", 1)[-1][:-4] + ".npy"))
        depth = out["depth"].numpy() / scale
        hit = out["opacity"].numpy() > 0.9
        assert hit.mean() > 0.9  # a closed room: nearly every ray ends on a surface
        errs.append(np.abs(depth[hit] - gt[hit]) / gt[hit])
    rel = np.concatenate(errs)
    print(f"depth relative error: median {np.median(rel):.4f}, p90 {np.quantile(rel, 0.9):.4f}")
    assert np.median(rel) < 0.05


@pytest.mark.dataset
def test_lego_reaches_21db_in_500_steps(dataset, tmp_path):
    """NeRF-synthetic lego at 200x200: the first 5 test views after 500 steps (under a minute on this 2-core
    CPU). A step budget, not a time budget: a loaded machine trains fewer steps in a minute, a fast one more.
    Measured over seeds 0-3: 21.89, 21.42, 22.10, 22.45 dB, so the bar sits half a dB under the worst."""
    from instantxr.renderer.nerf.evaluate import evaluate_views
    from instantxr.renderer.reconstruct import ReconstructOptions, reconstruct

    scene = tmp_path / "lego"
    reconstruct(dataset("lego_400"), scene, ReconstructOptions(max_side=200))
    t = Trainer(scene, TrainConfig(max_steps=500, val_every=1e9))
    t.run(on_progress=lambda s: None)
    r = evaluate_views(t.field, t.grid, t.cfg.render, load_views(scene, "test", None, 5))
    print(f"lego 200x200 after {t.train_seconds:.0f} s ({t.step} steps): {r['psnr']:.2f} dB, "
          f"{r['ms_per_frame']:.0f} ms/frame")
    assert r["psnr"] > 21.0


def weights(trainer):
    return torch.cat([p.detach().flatten() for p in trainer.field.parameters()])


def test_same_seed_same_model(example_scene, tmp_path):
    a = Trainer(example_scene, TrainConfig(max_steps=12, seed=3, **SMALL))
    b = Trainer(example_scene, TrainConfig(max_steps=12, seed=3, **SMALL))
    c = Trainer(example_scene, TrainConfig(max_steps=12, seed=4, **SMALL))
    for t in (a, b, c):
        for _ in range(12):
            t.train_step()
    assert torch.equal(weights(a), weights(b))
    assert not torch.equal(weights(a), weights(c))


def test_resume_continues_exactly(example_scene, tmp_path):
    import shutil

    scene = tmp_path / "scene"
    shutil.copytree(example_scene, scene, ignore=shutil.ignore_patterns("model.pt", "metrics.json"))
    straight = Trainer(scene, TrainConfig(max_steps=20, **SMALL))
    for _ in range(20):
        straight.train_step()
    first = Trainer(scene, TrainConfig(max_steps=20, **SMALL))
    for _ in range(10):
        first.train_step()
    first.save()
    resumed = Trainer(scene, TrainConfig(max_steps=20, **SMALL), resume=True)
    assert resumed.step == 10
    res = resumed.run(on_progress=lambda s: None)
    assert res.steps == 20
    torch.testing.assert_close(weights(resumed), weights(straight), atol=1e-6, rtol=0)


def test_appearance_codes_resume_exactly_and_the_saved_model_renders_the_typical_look(example_scene, tmp_path):
    """Per-photo appearance: training and resuming carry the codes; the model file renders with the most typical
    photo's look in the first colour layer's bias, as the trainer's validation does."""
    import shutil

    from instantxr.renderer.nerf.render import render_view

    scene = tmp_path / "scene"
    shutil.copytree(example_scene, scene, ignore=shutil.ignore_patterns("model.pt", "metrics.json"))
    cfg = lambda: TrainConfig(max_steps=20, appearance=4, **SMALL)  # noqa: E731
    straight = Trainer(scene, cfg())
    for _ in range(20):
        straight.train_step()
    first = Trainer(scene, cfg())
    for _ in range(10):
        first.train_step()
    first.save()
    resumed = Trainer(scene, cfg(), resume=True)
    resumed.run(on_progress=lambda s: None)
    torch.testing.assert_close(weights(resumed), weights(straight), atol=1e-6, rtol=0)
    torch.testing.assert_close(resumed.look.codes, straight.look.codes, atol=1e-6, rtol=0)
    assert resumed.look.codes.std(0).min() > 0  # the photos' codes differ
    resumed.save()
    views = load_views(scene, "test", None, 1)
    field, grid, rcfg, _ = checkpoint.load(scene / "model.pt")
    with resumed.baked():
        want = render_view(resumed.field, resumed.grid, rcfg, views.cameras[0], views.c2w[0])["rgb"]
    plain = render_view(resumed.field, resumed.grid, rcfg, views.cameras[0], views.c2w[0])["rgb"]
    got = render_view(field, grid, rcfg, views.cameras[0], views.c2w[0])["rgb"]
    torch.testing.assert_close(got, want, atol=2e-6, rtol=0)
    assert (plain - want).abs().max() > 2e-5, "the look changes the render (its projection starts at zero)"


def test_a_proposal_model_resumes_exactly_and_renders_with_its_proposal(example_scene, tmp_path):
    """--sampler proposal: the proposal network trains with the field, resumes with it (a preempted training Job
    draws what one run would have), and is what model.pt renders with; an asset's surface (t_max) ends its
    rays with the proposal's samples in front of it."""
    import shutil

    from instantxr.renderer.nerf.proposal import ProposalNet
    from instantxr.renderer.nerf.render import render_infer

    scene = tmp_path / "scene"
    shutil.copytree(example_scene, scene, ignore=shutil.ignore_patterns("model.pt", "metrics.json"))
    cfg = lambda: TrainConfig(max_steps=20, sampler="proposal", **SMALL)  # noqa: E731
    straight = Trainer(scene, cfg())
    straight.run(on_progress=lambda s: None)
    first = Trainer(scene, cfg())
    first.run(on_progress=lambda s: None, until=10)
    first.save()
    resumed = Trainer(scene, cfg(), resume=True)
    resumed.run(on_progress=lambda s: None)
    torch.testing.assert_close(weights(resumed), weights(straight), atol=1e-6, rtol=0)
    proposal_weights = lambda t: torch.cat([p.detach().flatten() for p in t.proposal.parameters()])  # noqa: E731
    torch.testing.assert_close(proposal_weights(resumed), proposal_weights(straight), atol=1e-6, rtol=0)
    assert (proposal_weights(resumed) - proposal_weights(first)).abs().max() > 0  # it trained after the resume
    resumed.save()
    field, sampler, rcfg, state = checkpoint.load(scene / "model.pt")
    assert isinstance(sampler, ProposalNet) and "render_grid" not in state
    views = load_views(scene, "test", None, 1)
    got = render_view(field, sampler, rcfg, views.cameras[0], views.c2w[0])
    want = render_view(resumed.field, resumed.proposal, rcfg, views.cameras[0], views.c2w[0])
    torch.testing.assert_close(got["rgb"], want["rgb"], atol=1e-6, rtol=0)
    from instantxr.renderer.camera import tile_rays

    o, d, _ = tile_rays(views.cameras[0], views.c2w[0], None)
    full = render_infer(field, sampler, o, d, rcfg, torch.zeros(1, 3))
    t_max = 0.5 * full.depth
    asset = torch.tensor([[0.0, 1.0, 0.0]])
    cut = render_infer(field, sampler, o, d, rcfg, asset, t_max=t_max)
    assert (cut.depth <= t_max + 1e-4).all()
    assert (cut.opacity <= full.opacity + 1e-4).float().mean() > 0.99  # what lies behind the asset is not seen


def test_cli_trains_a_proposal_model_that_renders_and_that_onnx_export_refuses(example_scene, tmp_path):
    out = tmp_path / "trained"
    r = cli("train", str(example_scene), str(out), "--steps", "20", "--sampler", "proposal")
    assert r.returncode == 0, r.stderr
    assert "proposal" in torch.load(out / "model.pt", weights_only=True)
    r = cli("render", str(out), "--view", "1", "--width", "48", "--out", str(tmp_path / "r"))
    assert r.returncode == 0, r.stderr
    assert np.isfinite(np.load(tmp_path / "r" / "depth.npy")).all()
    r = cli("export", str(out))
    assert r.returncode != 0 and "proposal network" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    r = cli("train", str(example_scene), str(out), "--steps", "25", "--resume")  # the grid, by default
    assert r.returncode != 0 and "trained with the proposal sampler" in r.stderr and "Traceback" not in r.stderr


def test_stops_on_target_psnr_and_time(example_scene):
    t = Trainer(example_scene, TrainConfig(max_steps=10_000, target_psnr=5.0, val_every=0.0, grid_warmup=8))
    res = t.run(on_progress=lambda s: None)
    assert res.stop_reason == "target_psnr" and res.steps < 10_000
    t = Trainer(example_scene, TrainConfig(max_steps=10_000, max_seconds=2.0, **SMALL))
    res = t.run(on_progress=lambda s: None)
    assert res.stop_reason == "time" and res.steps < 10_000


def cli(*args):
    return subprocess.run([sys.executable, "-m", "instantxr.renderer.cli", *args], capture_output=True, text=True)


def test_cli_train_render_and_skip(example_scene, tmp_path):
    out = tmp_path / "trained"
    r = cli("train", str(example_scene), str(out), "--steps", "30")
    assert r.returncode == 0, r.stderr
    assert "step" in r.stderr and "trained 30 steps" in r.stdout  # progress, then a summary
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["steps"] == 30 and metrics["curve"]
    r = cli("train", str(example_scene), str(out), "--steps", "30")
    assert r.returncode == 0 and "already trained" in r.stdout
    r = cli("render", str(out), "--view", "2", "--width", "64", "--tile", "0", "0", "32", "24", "--out",
            str(tmp_path / "r"))
    assert r.returncode == 0, r.stderr
    depth = np.load(tmp_path / "r" / "depth.npy")
    assert depth.shape == (24, 32) and np.isfinite(depth).all()


def test_cli_errors_are_one_line_and_nonzero(tmp_path):
    r = cli("train", str(tmp_path))
    assert r.returncode == 2 and "not a scene artifact" in r.stderr and "Traceback" not in r.stderr
    r = cli("render", str(tmp_path))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    for sub in ("example", "reconstruct", "train", "render", "eval", "export", "asset"):
        assert cli(sub, "--help").returncode == 0


def test_model_of_unknown_version_is_refused(trained_scene, tmp_path):
    state = torch.load(trained_scene / "model.pt", weights_only=True)
    state["version"] = 42
    torch.save(state, tmp_path / "model.pt")
    from instantxr.renderer.artifact import ArtifactError

    with pytest.raises(ArtifactError, match="version 42"):
        checkpoint.load(tmp_path / "model.pt")


@pytest.mark.parametrize("args, says", [
    (["render", "SCENE", "--width", "-10"], "argument --width: -10 is outside [1, 8192]"),
    (["render", "SCENE", "--pose", "1 2 3"], "a camera-to-world pose is 16 numbers"),
    (["render", "SCENE", "--device", "gpu"], "the device is auto, cpu, cuda or cuda:N"),
    (["render", "SCENE", "--width", "64", "--tile", "40", "0", "32", "24"], "is not inside the 64x48 image"),
    (["example", "OUT", "--width", "0"], "argument --width: 0 is outside [8, 4096]"),
    (["train", "SCENE", "--seconds", "-5"], "argument --seconds: -5 is outside (0, inf]"),
    (["up", "--synthetic", "5", "--fps", "0"], "argument --fps: 0 is outside (0, 240]"),
    (["up", "--synthetic", "5", "--renderers", "0"], "argument --renderers: 0 is outside [1, 64]"),
    (["train", "SCENE", "--steps", "many"], "argument --steps: 'many' is not an integer"),
    (["renderer", "SCENE", "--encoder", "ws://127.0.0.1:9/renderers", "--reuse", "cubic=3"],
     "argument --reuse: cubic=3 is outside [0, 1]"),
    (["renderer", "SCENE", "--encoder", "ws://127.0.0.1:9/renderers", "--reuse", "speed=9"],
     "argument --reuse: 'speed' is not one of tolerance"),
    (["renderer", "SCENE", "--encoder", "ws://127.0.0.1:9/renderers", "--reuse", "refresh=2.5"],
     "argument --reuse: refresh=2.5 is not a whole number"),
])
def test_bad_values_get_one_line_errors(trained_scene, tmp_path, args, says):
    """Before: tracebacks (--width -10, --pose "1 2 3", --device gpu, example --width 0) or silent acceptance
    (train --seconds -5 wrote a 0-step model and exited 0; up --fps 0, --renderers 0; an off-image tile)."""
    args = [str(trained_scene) if a == "SCENE" else str(tmp_path / "out") if a == "OUT" else a for a in args]
    r = cli(*args)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and says in r.stderr, r.stderr


@pytest.mark.slow
def test_training_saves_on_sigterm_and_the_same_command_resumes(example_scene, tmp_path):
    """Before: train saved only at the end: Ctrl-C or a preempted pod lost the whole run (and --resume had
    nothing to resume from). Now it checkpoints every --checkpoint-seconds and on SIGTERM; the same command
    run again (the Job's retry) carries on from there."""
    import shutil
    import signal

    scene = tmp_path / "scene"
    shutil.copytree(example_scene, scene)
    cmd = [sys.executable, "-m", "instantxr.renderer.cli", "train", str(scene), "--steps", "400", "--max-side", "64"]
    pr = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    for line in pr.stderr:  # the first progress line: it is training
        if line.startswith("step"):
            break
    pr.send_signal(signal.SIGTERM)
    out, err = pr.communicate(timeout=120)
    assert pr.returncode == 1 and "interrupted at step" in err and (scene / "model.pt").is_file(), err
    stopped = int(err.split("interrupted at step ")[1].split(";")[0])
    assert 0 < stopped < 400 and not (scene / "metrics.json").exists()
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0 and f"resuming an interrupted run at step {stopped}" in r.stderr, r.stderr
    assert json.loads((scene / "metrics.json").read_text())["steps"] == 400


def test_training_serves_its_progress_while_it_runs(example_scene, tmp_path):
    """The operator reads a train pod's GET /progress into the Scene's status: step, budget, validation PSNR
    (null before the first), seconds in and left; other paths are 404, and it is gone when training ends."""
    import socket
    import urllib.error
    import urllib.request

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    cmd = [sys.executable, "-m", "instantxr.renderer.cli", "train", str(example_scene), str(tmp_path / "out"),
           "--steps", "400", "--max-side", "64", "--progress-port", str(port), "--progress-host", "127.0.0.1"]
    pr = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        for line in pr.stderr:  # the first progress line: it is training, so it serves
            if line.startswith("step"):
                break
        seen = []
        while len(seen) < 2 and pr.poll() is None:
            got = json.loads(urllib.request.urlopen(f"http://127.0.0.1:{port}/progress", timeout=5).read())
            if not seen or got["step"] > seen[-1]["step"]:
                seen.append(got)
        assert len(seen) == 2, "training ended before its progress moved"
        for p in seen:
            assert set(p) == {"step", "steps", "val_psnr", "seconds", "seconds_left"} and p["steps"] == 400
            assert 0 < p["step"] <= 400 and p["seconds"] >= 0 and 0 <= p["seconds_left"] < 1e4
            assert p["val_psnr"] is None or 0 < p["val_psnr"] < 100
        with pytest.raises(urllib.error.HTTPError, match="404"):
            urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=5)
        _, err = pr.communicate(timeout=600)
        assert pr.returncode == 0, err
    finally:
        pr.kill()
    with pytest.raises(OSError):
        urllib.request.urlopen(f"http://127.0.0.1:{port}/progress", timeout=2)


def test_a_slow_progress_client_holds_nobody_up():
    """A client that sends a byte of its request and stalls neither stops others reading the progress nor holds
    up closing (the end of training and its save)."""
    import socket
    import threading
    import urllib.request

    from instantxr.renderer.progress import ProgressServer

    server = ProgressServer(lambda: {"step": 1}, 0, "127.0.0.1")
    slow = socket.create_connection(("127.0.0.1", server.port))
    slow.send(b"G")  # and nothing more for now: it holds its connection open
    # (one server thread would still be reading the slow request: this read would time out)
    got = json.loads(urllib.request.urlopen(f"http://127.0.0.1:{server.port}/progress", timeout=3).read())
    assert got == {"step": 1}
    closing = threading.Thread(target=server.close)
    closing.start()
    closing.join(30)  # a hang guard, not a measure
    assert not closing.is_alive(), "closing waits for the slow client"
    slow.close()


def test_an_unbounded_scene_learns_what_lies_past_its_box(example_scene, tmp_path):
    """The room with its box shrunk to the middle third: its walls, floor and furniture stand past the box, as a
    real capture's room or street does. Bounded, nothing past the box exists; contracted, it is learned. Same
    box, same steps, same seed."""
    import shutil

    scores = {}
    for unbounded in (False, True):
        scene = tmp_path / f"room-{unbounded}"
        shutil.copytree(example_scene, scene, ignore=shutil.ignore_patterns("model.pt", "metrics.json"))
        meta = json.loads((scene / "scene.json").read_text())
        meta.update(aabb=[[-1.0, 0.5, -0.8], [1.0, 2.5, 0.8]], unbounded=unbounded)
        (scene / "scene.json").write_text(json.dumps(meta))
        t = Trainer(scene, TrainConfig(max_steps=150, target_samples=1 << 13, val_every=1e9, seed=0))
        t.run(on_progress=lambda s: None)
        scores[unbounded] = evaluate_views(t.field, t.grid, t.cfg.render, load_views(scene, "test"))["psnr"]
    print(f"room past a small box, 150 steps: bounded {scores[False]:.2f} dB, contracted {scores[True]:.2f} dB")
    assert scores[True] > scores[False] + 2.0


def test_the_saved_model_renders_with_a_finer_grid_baked_from_the_trained_one(trained_scene):
    """Training ends by baking a grid twice as fine to render with, occupied only inside the training grid's
    occupied cells: fewer samples a ray for the same picture (the room at 1500 steps, `make bench-proposal`:
    24.3 -> 15.4 samples per ray, 24.96 -> 24.92 dB; here 19.7 -> 14.2, 24.71 -> 24.45). The trainer resumes on
    its own grid."""
    field, fine, rcfg, _ = checkpoint.load(trained_scene / "model.pt")
    _, coarse, _, _ = checkpoint.load(trained_scene / "model.pt", bake=False)
    assert fine.res == 2 * coarse.res
    r = coarse.res
    inside = coarse.occupied.reshape(r, r, r).repeat_interleave(2, 0).repeat_interleave(2, 1).repeat_interleave(2, 2)
    assert not (fine.occupied & ~inside.reshape(-1)).any()
    views = load_views(trained_scene, "test", None, 2)
    before, after = evaluate_views(field, coarse, rcfg, views), evaluate_views(field, fine, rcfg, views)
    print(f"training grid: {before['samples_per_ray']:.2f} samples/ray, {before['psnr']:.2f} dB; "
          f"baked: {after['samples_per_ray']:.2f}, {after['psnr']:.2f} dB")
    assert after["samples_per_ray"] < 0.8 * before["samples_per_ray"]
    assert after["psnr"] > before["psnr"] - 0.3  # 0.26 dB here: a sub-cell whose probes all miss is dropped
