"""`instantxr`: the one command-line entry point, one sub-command per pipeline stage."""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from pathlib import Path


class Parser(argparse.ArgumentParser):
    """argparse whose errors are the one line every other failure is (no usage dump)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")


def bounded(kind, lo: float, hi: float = math.inf, lo_open: bool = False):
    """An argparse type: a number of `kind` in [lo, hi] ((lo, hi] with lo_open), said plainly when not."""
    def parse(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {'an integer' if kind is int else 'a number'}") from None
        if math.isnan(v) or v > hi or v < lo or (lo_open and v == lo):
            raise argparse.ArgumentTypeError(f"{text} is outside {'(' if lo_open else '['}{lo:g}, {hi:g}]")
        return v
    return parse


def reuse_config(text: str):
    from .reuse import ReuseConfig

    try:
        return ReuseConfig.parse(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def device(text: str) -> str:
    if text in ("auto", "cpu", "cuda") or re.fullmatch(r"cuda:\d{1,2}", text):
        return text
    raise argparse.ArgumentTypeError(f"{text!r}: the device is auto, cpu, cuda or cuda:N")


SIDE, COUNT, SECONDS = bounded(int, 1, 8192), bounded(int, 1, 1 << 31), bounded(float, 0, lo_open=True)
PORT = bounded(int, 0, 65535)


def report(a, result: dict) -> None:
    """--report PATH: the command's result as one line of JSON (a Kubernetes Job's termination message)."""
    if getattr(a, "report", None):
        Path(a.report).write_text(json.dumps(result))


def cmd_fetch(a) -> None:
    from .fetch import fetch

    r = fetch(a.source, Path(a.out), a.sha256, allow_private=a.allow_private_networks)
    print(f"{a.out}: {r['photos']} photos from {a.source}" + (" (already there)" if r["skipped"] else ""))
    report(a, r)


def cmd_example(a) -> None:
    from .example import write_example

    poses = write_example(Path(a.out), a.views, a.width, a.height, seed=a.seed)
    print(f"wrote {len(poses.frames)} photos with poses and depth to {a.out}")


def cmd_reconstruct(a) -> None:
    from .artifact import ArtifactError
    from .reconstruct import ReconstructOptions, pose_source, reconstruct

    if a.require_poses and not pose_source(Path(a.photos)):
        raise ArtifactError(f"{a.photos}: the photo set should carry its poses (transforms.json, a COLMAP "
                            "sparse/0 or LLFF poses_bounds.npy) and does not")
    opts = ReconstructOptions(max_side=a.max_side, force_sfm=a.force_sfm, mapper=a.mapper,
                              camera_height=a.camera_height, stills=a.stills, unbounded=a.unbounded,
                              matching=a.matching)
    m = reconstruct(Path(a.photos), Path(a.out), opts)
    print(f"scene artifact {a.out}: {m.extra.get('registered')} posed photos ({m.source}), "
          f"box {[[round(v, 3) for v in row] for row in m.aabb.tolist()]}")
    report(a, {"registered": m.extra.get("registered"), "source": m.source})


def train_config(a):
    from .nerf.field import FieldConfig
    from .nerf.render import RenderConfig
    from .nerf.train import TrainConfig

    field = FieldConfig(log2_table=a.log2_table) if a.log2_table else FieldConfig()
    return TrainConfig(max_steps=a.steps, max_seconds=a.seconds, target_psnr=a.target_psnr, seed=a.seed,
                       max_side=a.max_side, device=a.device, grid_res=a.grid_res, field=field,
                       render=RenderConfig(n_steps=a.march_steps), appearance=a.appearance,
                       opaque_weight=a.opaque_weight, sampler=a.sampler)


def cmd_train(a) -> None:
    import hashlib
    import shutil

    from .artifact import atomic_write_text, read_manifest
    from .nerf.train import Trainer, config_json

    scene = Path(a.scene)
    manifest = read_manifest(scene)
    out = Path(a.out) if a.out else scene
    if out.resolve() != scene.resolve():
        shutil.copytree(scene, out, dirs_exist_ok=True, ignore=shutil.ignore_patterns("model.pt", "metrics.json"))
    cfg = train_config(a)
    config_sha = hashlib.sha256(config_json(cfg).encode()).hexdigest()
    metrics_path = out / "metrics.json"
    if not a.resume and not a.force and metrics_path.is_file() and (out / "model.pt").is_file():
        old = json.loads(metrics_path.read_text())
        if old.get("inputs_sha256") == manifest.inputs_sha256 and old.get("config_sha256") == config_sha:
            print(f"{out}: already trained from these inputs with this configuration "
                  f"(val PSNR {old['val_psnr']:.2f} dB); --force to retrain")
            report(a, {k: old.get(k) for k in ("steps", "val_psnr", "train_seconds")} | {"skipped": True})
            return
    interrupted = _interrupted_run(out, manifest.inputs_sha256, config_json(cfg))
    atomic_write_text(out / "train_config.json", config_json(cfg))  # the run's config, before it starts
    trainer = Trainer(out, cfg, resume=a.resume or interrupted)
    if interrupted:  # a preempted pod's retry, or a Ctrl-C: carry on from the last checkpoint
        print(f"resuming an interrupted run at step {trainer.step}", file=sys.stderr)
    print(f"training on {trainer.dev}: {len(trainer.train_views)} views at {trainer.train_views.size_text()}",
          file=sys.stderr)
    res = _run_serving_progress(trainer, a)
    if res.stop_reason == "interrupted":
        raise SystemExit(f"instantxr train: interrupted at step {res.steps}; saved, and the same command resumes")
    trainer.save()
    metrics = {"steps": res.steps, "train_seconds": round(res.train_seconds, 2), "val_psnr": res.val_psnr,
               "stop_reason": res.stop_reason, "samples_per_ray": res.samples_per_ray, "curve": res.curve,
               "bake_seconds": round(trainer.bake_seconds, 2),
               "device": str(trainer.dev), "inputs_sha256": manifest.inputs_sha256, "config_sha256": config_sha}
    atomic_write_text(metrics_path, json.dumps(metrics, indent=1))
    print(f"trained {res.steps} steps in {res.train_seconds:.1f}s (stopped: {res.stop_reason}); "
          f"validation PSNR {res.val_psnr:.2f} dB; model {out / 'model.pt'}")
    # with the count of posed photos: the operator's metric when no reconstruct stage reported it
    report(a, {k: metrics[k] for k in ("steps", "val_psnr", "train_seconds", "stop_reason")}
           | {"registered": manifest.extra.get("registered")})


def _interrupted_run(out: Path, inputs_sha256: str, config: str) -> bool:
    """A checkpoint of these inputs and this configuration, without the metrics a finished run writes."""
    if (out / "metrics.json").is_file() or not (out / "model.pt").is_file():
        return False
    try:
        return (out / "train_config.json").read_text() == config and _checkpoint_inputs(out) == inputs_sha256
    except OSError:
        return False


def _checkpoint_inputs(out: Path) -> str | None:
    from .artifact import ArtifactError
    from .nerf import checkpoint

    try:
        return checkpoint.load(out / "model.pt", "cpu")[3].get("inputs_sha256")
    except ArtifactError:  # a torn or foreign file: simply not a run to resume
        return None


def _run_serving_progress(trainer, a):
    """Train; with --progress-port, serve how far it is (the operator reads it into the Scene's status)."""
    from contextlib import nullcontext

    from .progress import ProgressServer

    serving = ProgressServer(trainer.progress, a.progress_port, a.progress_host) if a.progress_port else nullcontext()
    with serving:
        return _run_saving_on_signals(trainer, a.checkpoint_seconds)


def _run_saving_on_signals(trainer, every: float):
    import signal

    def stop(*_):
        trainer.stop_requested = True

    old = {sig: signal.signal(sig, stop) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        return trainer.run(checkpoint_every=every)
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)


def parse_pose(text: str):
    import numpy as np

    from .artifact import ArtifactError, check_rigid

    p = Path(text)
    try:
        vals = json.loads(p.read_text()) if p.is_file() else [float(v) for v in text.replace(",", " ").split()]
        m = np.asarray(vals, dtype=np.float64).reshape(4, 4)
    except (ValueError, TypeError, OSError):
        raise ArtifactError(f"--pose {text[:60]!r}: a camera-to-world pose is 16 numbers or a JSON file of them") \
            from None
    return check_rigid(m, "--pose")


def cmd_render(a) -> None:
    import numpy as np
    from PIL import Image

    from .artifact import ArtifactError, read_transforms
    from .camera import Tile
    from .compose import HybridScene
    from .nerf.train import pick_device

    scene = Path(a.scene)
    hybrid = HybridScene(scene, str(pick_device(a.device)), placements=[] if a.no_assets else None)
    poses = read_transforms(scene / "transforms.json")
    k = poses.intrinsics
    if a.pose:
        c2w = parse_pose(a.pose)
    else:
        if not 0 <= a.view < len(poses.frames):
            raise ArtifactError(f"--view {a.view}: the scene has views 0..{len(poses.frames) - 1}")
        c2w, k = poses.frames[a.view].c2w, poses.camera(poses.frames[a.view])
    k = k.scaled(a.width or k.w, a.height or round((a.width or k.w) * k.h / k.w))
    tile = Tile(*a.tile) if a.tile else None
    if tile and (tile.w < 1 or tile.h < 1 or tile.x + tile.w > k.w or tile.y + tile.h > k.h):
        raise ArtifactError(f"--tile {' '.join(map(str, a.tile))} is not inside the {k.w}x{k.h} image")
    out = hybrid.render(k, c2w, a.time, tile, a.mode, white_bg=a.white)
    metres = out["depth"].numpy() / hybrid.manifest.metres_to_scene
    dst = Path(a.out)
    dst.mkdir(parents=True, exist_ok=True)
    Image.fromarray((out["rgb"].numpy() * 255 + 0.5).astype(np.uint8)).save(dst / "rgb.png")
    np.save(dst / "depth.npy", metres.astype(np.float32))
    np.save(dst / "opacity.npy", out["opacity"].numpy())
    assets = f"{len(hybrid.assets)} asset(s), GL pass {'on' if out['gl_pass'] else 'skipped'}"
    print(f"wrote {dst}/rgb.png, depth.npy (metres along the camera axis), opacity.npy "
          f"({out['samples'] / max(metres.size, 1):.1f} samples per ray; {assets})")


def cmd_asset_add(a) -> None:
    from .artifact import ArtifactError, read_manifest
    from .assets.gltf import AssetError, load
    from .assets.placement import Placement, read_placements, write_placements
    from .assets.sync import copy_model

    scene, src = Path(a.scene), Path(a.file)
    read_manifest(scene)
    name = a.name or src.stem
    try:
        load(src, name)  # refuse a model that cannot be drawn before it enters the scene
    except AssetError as e:
        raise ArtifactError(str(e)) from e
    (scene / "assets").mkdir(exist_ok=True)
    dst = copy_model(src, scene / "assets", name)
    try:
        load(dst, name)  # the copy, with everything it names, loads on its own
    except AssetError as e:
        raise ArtifactError(str(e)) from e
    placement = Placement(name, str(dst.relative_to(scene)), a.translation, a.rotation, a.scale)
    if a.drop:
        placement = dropped(scene, placement, load(dst, name))
    write_placements(scene, [p for p in read_placements(scene) if p.name != name] + [placement])
    print(f"placed {name!r} ({dst.relative_to(scene)}) at {[round(v, 4) for v in placement.translation]} m, "
          f"scale {a.scale}")


def dropped(scene: Path, placement, model):
    """The placement moved down (or up) until the model's lowest point rests on the trained field's first
    surface below its translation."""
    from dataclasses import replace

    import numpy as np

    from .artifact import ArtifactError, read_manifest
    from .assets.gltf import box_corners
    from .nerf import checkpoint
    from .surfaces import heights_below

    if not (scene / "model.pt").is_file():
        raise ArtifactError(f"{scene}: --drop stands the asset on the trained field's surfaces; train first")
    field, *_ = checkpoint.load(scene / "model.pt")
    m = placement.xr_from_model()
    bottom = float((box_corners(model.bounds()) @ m[:3, :3].T + m[:3, 3])[:, 1].min())  # its lowest point, metres
    (surface,) = heights_below(field, read_manifest(scene), np.array([placement.translation]))
    if not np.isfinite(surface):
        raise ArtifactError(f"--drop: nothing below {list(placement.translation)} in the trained scene")
    x, y, z = placement.translation
    print(f"dropped onto the surface at {surface:.3f} m")
    return replace(placement, translation=(x, y + surface - bottom, z))


def cmd_asset_sync(a) -> None:
    from .artifact import read_manifest
    from .assets.sync import sync

    scene = Path(a.scene)
    read_manifest(scene)
    try:
        spec = json.loads(a.spec)
    except json.JSONDecodeError as e:
        from .artifact import ArtifactError

        raise ArtifactError(f"--spec is not JSON ({e})") from e
    placed = sync(scene, spec, Path(a.photos) if a.photos else None, a.allow_private_networks)
    print(f"{scene}: {len(placed)} asset(s) placed: {', '.join(p.name for p in placed) or 'none'}")
    report(a, {"assets": len(placed)})


def cmd_align(a) -> None:
    import numpy as np

    from .alignment import Correction, corrected
    from .artifact import ArtifactError, read_manifest, write_manifest

    scene = Path(a.scene)
    m = read_manifest(scene)
    found = m.extra.get("alignment_found", {"scene_from_xr": m.scene_from_xr.tolist()})
    if "alignment_found" not in m.extra:
        m.extra["alignment_found"] = found  # the first correction keeps what reconstruct found, once
    c = Correction(a.camera_height, a.metres_per_unit, tuple(a.translation), a.yaw)
    try:
        base = np.asarray(found["scene_from_xr"], dtype=np.float64)
        if base.shape != (4, 4) or not np.isfinite(base).all() or abs(np.linalg.det(base[:3, :3])) < 1e-12:
            raise ValueError("its alignment_found is not an invertible 4x4 transform")
        m.scene_from_xr = corrected(base, found, c)
    except (ValueError, TypeError, KeyError) as e:
        raise ArtifactError(f"{scene}: {e}") from None
    m.extra["alignment"] = {k: v for k, v in vars(c).items() if v not in (None, 0.0, (0.0, 0.0, 0.0))}
    write_manifest(scene, m)  # scene.json alone: the poses, the model and the assets (in metres) stay
    print(f"{scene}: 1 m = {m.metres_to_scene:.4f} scene units; scene_from_xr rewritten "
          f"({m.extra['alignment'] or 'as reconstruct found it'})")
    report(a, {"alignment": m.extra["alignment"]})


def cmd_export(a) -> None:
    from .nerf.onnx_export import export

    out = export(Path(a.scene))
    print(f"wrote {out} and {out.with_suffix('.npz')}")


def cmd_eval(a) -> None:
    from .nerf.evaluate import evaluate

    res = evaluate(Path(a.scene), a.split, a.limit, a.max_side, a.device, Path(a.save) if a.save else None)
    lpips = f"LPIPS {res['lpips']:.4f}" if res["lpips"] is not None else "no LPIPS (its weights: make deps)"
    print(f"{res['views']} {a.split} views: PSNR {res['psnr']:.2f} dB, SSIM {res['ssim']:.4f}, {lpips}, "
          f"{res['ms_per_frame']:.0f} ms/frame, {res['samples_per_ray']:.1f} samples/ray"
          + (f"; truth | render | error images in {a.save}" if a.save else ""))


def _run_until_signal(main_coro_factory) -> None:
    import asyncio
    import signal

    async def runner():
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        await main_coro_factory(stop)

    asyncio.run(runner())


POOL_TOKEN_ENV = "INSTANTXR_POOL_TOKEN"  # a pooled renderer's: what POST /assign must carry


def cmd_renderer(a) -> None:
    from .daemon import Daemon, PatternBackend, SceneBackend, serve
    from .nerf.train import pick_device

    if a.synthetic is not None:
        backend = PatternBackend(a.synthetic, a.sigma, a.seed)
    else:
        from .artifact import read_manifest

        read_manifest(Path(a.scene))  # a clear error before anything starts
        backend = SceneBackend(Path(a.scene), str(pick_device(a.device)), reuse_config=a.reuse)
    from instantxr.encoder import protocol as p

    try:
        if a.pool:  # a warm renderer: its session's encoder and token come later, through POST /assign
            daemon = Daemon(backend, "", pool_token=p.read_token(None, POOL_TOKEN_ENV), keep=a.assignment_file)
            daemon.resume()
        else:
            daemon = Daemon(backend, a.encoder, p.read_token(a.token_file, p.RENDERER_TOKEN_ENV))
    except ValueError as e:
        raise SystemExit(f"renderer: {e}") from None
    _run_until_signal(lambda stop: serve(daemon, a.host, a.port, stop))


def cmd_up(a) -> None:
    from instantxr.encoder.up import up

    scene = None
    if a.synthetic is None and not a.scene:
        raise SystemExit("instantxr up: give a scene artifact (or --synthetic MS for a test pattern)")
    host, tls, url_host, on_ready = where_to_serve(a)  # bad TLS options fail before any training
    if a.synthetic is None:
        from .artifact import read_manifest

        scene = Path(a.scene)
        read_manifest(scene)
        if not (scene / "model.pt").exists():
            print(f"{scene}: not trained yet; training for {a.train_seconds:g} s first", file=sys.stderr)
            from .nerf.train import TrainConfig, Trainer

            t = Trainer(scene, TrainConfig(max_seconds=a.train_seconds))
            t.run()
            t.save()
    try:
        sys.exit(up(scene, a.renderers, host, a.port, a.eye_width, a.fps, a.mode, a.synthetic, a.device,
                    stop_after=a.stop_after, start=a.start, tls=tls, url_host=url_host, on_ready=on_ready,
                    session_flags=session_flags(a)))
    except (RuntimeError, TimeoutError) as e:  # a child that died at start (a port in use) said why already
        raise SystemExit(f"instantxr up: {e}") from None


def session_flags(a) -> tuple[str, ...]:
    """The encoder's options for how frames are made, from up's."""
    return (*(["--no-depth"] if a.no_depth else []), *(["--no-reuse"] if a.no_reuse else []),
            "--foveation", a.foveation, *(["--dynamic-resolution"] if a.dynamic_resolution else []))


def where_to_serve(a):
    """-> (host, (cert, key) or None, the host the URL names, what to print once ready). With --lan: every
    address, HTTPS, and the LAN URL with a QR code and how to open it on a headset."""
    from instantxr.encoder import lan

    if bool(a.cert) != bool(a.key):
        raise SystemExit("instantxr up: --cert and --key go together")
    host = a.host or ("0.0.0.0" if a.lan else "127.0.0.1")
    if not a.lan:
        if host not in ("127.0.0.1", "localhost") and not a.cert:
            print(f"warning: serving plain HTTP on {host}: a headset's browser allows WebXR only over HTTPS "
                  "(use --lan)", file=sys.stderr)
        return host, (a.cert, a.key) if a.cert else None, None, None
    address = lan.lan_address() if host == "0.0.0.0" else host
    tls = (a.cert, a.key) if a.cert else tuple(map(str, lan.certificate(lan.tls_dir(), lan.names_for(address))))

    def on_ready(url: str, _token: str) -> None:
        print(lan.qr_code(url), flush=True)
        print(f"Open it on the headset (same network). Its browser warns once about this machine's own "
              f"certificate ({tls[0]}): Advanced, then proceed. Or over USB: adb reverse tcp:{a.port} tcp:{a.port}, "
              f"then open {url.replace(address, 'localhost', 1)}", flush=True)

    return host, tls, address, on_ready


def start_spot(text: str) -> str:
    from instantxr.encoder.protocol import ProtocolError, parse_start

    try:
        parse_start(text)
    except ProtocolError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return text


PRIVATE_HELP = "let URLs reach private addresses (10/8, 172.16/12, 192.168/16, fc00::/7: an in-cluster store)"
REPORT_HELP = "write the result (or the error) as one line to this file, e.g. /dev/termination-log"


def build_parser() -> argparse.ArgumentParser:
    from instantxr.encoder.resolution import LEVELS  # pure: no torch, no network

    p = Parser(prog="instantxr", description=__doc__)  # its sub-command parsers are Parsers too
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    s = sub.add_parser("example", help="render the built-in example room (photos, poses, depth)")
    s.add_argument("out")
    s.add_argument("--views", type=bounded(int, 4, 10000), default=32)
    s.add_argument("--width", type=bounded(int, 8, 4096), default=320)
    s.add_argument("--height", type=bounded(int, 8, 4096), default=240)
    s.add_argument("--seed", type=int, default=0)
    s.set_defaults(run=cmd_example)

    s = sub.add_parser("fetch", help="photos from an http(s) archive (checked by sha256), a local archive or a folder")
    s.add_argument("source")
    s.add_argument("--out", required=True, help="the folder to fill (made atomically; unchanged inputs: no-op)")
    s.add_argument("--sha256", help="what a downloaded archive must hash to (required for URLs)")
    s.add_argument("--allow-private-networks", action="store_true", help=PRIVATE_HELP)
    s.add_argument("--report", help=REPORT_HELP)
    s.set_defaults(run=cmd_fetch)

    s = sub.add_parser("reconstruct", help="photos or a video -> posed scene artifact (SfM unless poses are given)")
    s.add_argument("photos", help="a folder of photos (with transforms.json if posed), or a video file")
    s.add_argument("out")
    s.add_argument("--max-side", type=bounded(int, 16, 8192), default=800, help="longest image side kept (default 800)")
    s.add_argument("--force-sfm", action="store_true", help="run SfM even if the photos carry poses")
    s.add_argument("--camera-height", type=bounded(float, 0.05, 1000), default=None, metavar="M",
                   help="metres above the floor the photos were taken from: the scene's scale (SfM default: "
                   "1.5, a handheld capture; given poses keep their own frame unless it is given)")
    s.add_argument("--mapper", choices=("auto", "incremental", "global"), default="auto",
                   help="auto (default): incremental, then global (GLOMAP) if photos were left out")
    s.add_argument("--matching", choices=("auto", "exhaustive", "sequential", "retrieval"), default="auto",
                   help="which photo pairs are matched; auto (default): every pair up to 150 photos, each photo "
                   "with its look-alikes above (retrieval), a video's stills with their neighbours (sequential)")
    s.add_argument("--stills", type=bounded(int, 3, 1000), default=100, metavar="N",
                   help="from a video: the sharpest frame of each of N equal stretches (default 100)")
    s.add_argument("--require-poses", action="store_true", help="fail unless the photo set carries its poses")
    extent = s.add_mutually_exclusive_group()
    extent.add_argument("--unbounded", dest="unbounded", action="store_const", const=True, default=None,
                        help="the photos see past the scene box (a room, a street): space past it is contracted "
                        "(default: decided from the photos)")
    extent.add_argument("--bounded", dest="unbounded", action="store_const", const=False,
                        help="the scene is its box (an object, a closed room)")
    s.add_argument("--report", help=REPORT_HELP)
    s.set_defaults(run=cmd_reconstruct)

    s = sub.add_parser("train", help="train the radiance field of a scene artifact")
    s.add_argument("scene")
    s.add_argument("out", nargs="?", help="artifact to write (default: SCENE itself)")
    s.add_argument("--steps", type=COUNT, default=20000, help="step budget (default 20000)")
    s.add_argument("--seconds", type=SECONDS, default=math.inf, help="training-time budget")
    s.add_argument("--target-psnr", type=bounded(float, 0, lo_open=True), default=math.inf,
                   help="stop at this validation PSNR")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--max-side", type=bounded(int, 16, 8192), default=None, help="train on photos resized to this side")
    s.add_argument("--device", type=device, default="auto", help="auto, cpu or cuda")
    s.add_argument("--grid-res", type=bounded(int, 8, 512), default=64, help="occupancy grid cells per side")
    s.add_argument("--log2-table", type=bounded(int, 10, 26), default=None, help="hash table size per level (log2)")
    s.add_argument("--sampler", choices=["grid", "proposal"], default="grid",
                   help="where a ray's samples go: the occupancy grid (default), or a proposal network's 16 per ray "
                        "(real photos: sharper, see make bench-proposal; no ONNX export)")
    s.add_argument("--march-steps", type=bounded(int, 16, 8192), default=512,
                   help="marching steps across the box diagonal")
    s.add_argument("--checkpoint-seconds", type=SECONDS, default=60.0,
                   help="save the model this often, and on SIGTERM/SIGINT (default 60; --resume continues)")
    s.add_argument("--resume", action="store_true", help="continue from SCENE/model.pt")
    s.add_argument("--force", action="store_true", help="retrain even if inputs and config are unchanged")
    s.add_argument("--appearance", type=bounded(int, 0, 64), default=0, metavar="N",
                   help="learn an N-number appearance per photo (exposure, white balance); 0: off (default)")
    s.add_argument("--opaque-weight", type=bounded(float, 0, 10), default=0.05, metavar="W",
                   help="photos without alpha: weight of the light a ray lets through (every pixel saw a surface; "
                        "default 0.05; 0 for photos whose background is a flat colour to see through)")
    s.add_argument("--progress-port", type=bounded(int, 1, 65535), default=None, metavar="PORT",
                   help="serve GET /progress (step, validation PSNR, seconds left) as JSON on this port")
    s.add_argument("--progress-host", default="0.0.0.0", help="address --progress-port listens on (default all)")
    s.add_argument("--report", help=REPORT_HELP)
    s.set_defaults(run=cmd_train)

    s = sub.add_parser("render", help="render RGB, metric depth and opacity of one view")
    s.add_argument("scene")
    s.add_argument("--pose", help="camera-to-world 4x4 (16 numbers, or a JSON file)")
    s.add_argument("--view", type=bounded(int, 0), default=0, help="use the pose of this stored view")
    s.add_argument("--width", type=SIDE)
    s.add_argument("--height", type=SIDE)
    s.add_argument("--tile", type=bounded(int, 0, 8192), nargs=4, metavar=("X", "Y", "W", "H"))
    s.add_argument("--white", action="store_true", help="white background (NeRF-synthetic)")
    s.add_argument("--time", type=bounded(float, -1e9, 1e9), default=0.0,
                   help="scene time in seconds (animated assets)")
    s.add_argument("--mode", default="transmittance", choices=["transmittance", "depth-test"],
                   help="how assets are composited (default transmittance)")
    s.add_argument("--no-assets", action="store_true", help="the NeRF alone")
    s.add_argument("--device", type=device, default="auto")
    s.add_argument("--out", default="render-out")
    s.set_defaults(run=cmd_render)

    s = sub.add_parser("asset", help="place glTF assets in a scene")
    asub = s.add_subparsers(dest="asset_command", required=True, metavar="ACTION")
    s = asub.add_parser("add", help="copy a .glb/.gltf into SCENE/assets and place it (XR metres)")
    s.add_argument("scene")
    s.add_argument("file")
    s.add_argument("--name", help="default: the file name without suffix")
    s.add_argument("--translation", type=bounded(float, -1e6, 1e6), nargs=3, default=(0.0, 0.0, 0.0),
                   metavar=("X", "Y", "Z"))
    s.add_argument("--rotation", type=bounded(float, -1e6, 1e6), nargs=4, default=(0.0, 0.0, 0.0, 1.0),
                   metavar=("X", "Y", "Z", "W"), help="unit quaternion")
    s.add_argument("--scale", type=bounded(float, 0, 1e6, lo_open=True), default=1.0)
    s.add_argument("--drop", action="store_true",
                   help="stand it on the first surface the trained field has below X Y Z (a table, the floor)")
    s.set_defaults(run=cmd_asset_add)
    s = asub.add_parser("sync", help="make SCENE's assets exactly a list (JSON: name, source, transform)")
    s.add_argument("scene")
    s.add_argument("--spec", required=True, help='[{"name": "cube", "source": URL or photos/..., "transform": {...}}]')
    s.add_argument("--photos", help="the photo folder that photos/... sources are relative to")
    s.add_argument("--allow-private-networks", action="store_true", help=PRIVATE_HELP)
    s.add_argument("--report", help=REPORT_HELP)
    s.set_defaults(run=cmd_asset_sync)

    s = sub.add_parser("renderer", help="renderer daemon: joins an encoder and renders the frames it asks for")
    s.add_argument("scene", nargs="?", help="scene artifact (omit with --synthetic)")
    join = s.add_mutually_exclusive_group(required=True)
    join.add_argument("--encoder", help="the encoder's renderer endpoint, ws://HOST:PORT/renderers")
    join.add_argument("--pool", action="store_true", help="load the scene and wait to be assigned to a session "
                      f"(POST /assign with the token in ${POOL_TOKEN_ENV})")
    s.add_argument("--assignment-file", type=Path, default=None,
                   help="where --pool keeps its assignment, so a restarted renderer rejoins its session "
                   "(in a pod: a file on its emptyDir)")
    s.add_argument("--token-file", help="file holding the renderer token (default: $INSTANTXR_RENDERER_TOKEN)")
    s.add_argument("--host", default="127.0.0.1", help="address of the /healthz and /metrics port")
    s.add_argument("--port", type=PORT, default=8081, help="health and metrics port (0: any free port)")
    s.add_argument("--device", type=device, default="auto")
    s.add_argument("--synthetic", type=bounded(float, 0, 60000), metavar="MS",
                   help="no scene: a test pattern after MS ms (median)")
    s.add_argument("--sigma", type=bounded(float, 0, 10), default=0.0,
                   help="lognormal sigma of the synthetic render time")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--reuse", type=reuse_config, metavar="K=V,...",
                   help="frame-to-frame reuse's settings to change (tolerance=0.1,refresh=32; renderer/reuse.py)")
    s.set_defaults(run=cmd_renderer)

    # the encoder is its own program (instantxr-encoder): `instantxr encoder ARGS` hands ARGS to it
    sub.add_parser("encoder", add_help=False, help="session server: clients, scheduling, reordering, H.264 streaming")

    s = sub.add_parser("up", help="run a session on this machine: the encoder and N renderers")
    s.add_argument("scene", nargs="?")
    s.add_argument("--renderers", type=bounded(int, 1, 64), default=1)
    s.add_argument("--host", default=None, help="address to serve on (default 127.0.0.1; with --lan 0.0.0.0)")
    s.add_argument("--port", type=bounded(int, 1, 65535), default=8080)
    s.add_argument("--lan", action="store_true", help="for a headset on this network: HTTPS on every address "
                   "(a certificate made on first run and kept, unless --cert and --key), the LAN URL and its QR code")
    s.add_argument("--cert", help="TLS certificate to serve HTTPS with (with --key)")
    s.add_argument("--key", help="its private key")
    s.add_argument("--eye-width", type=bounded(int, 16, 4096), default=320)
    s.add_argument("--fps", type=bounded(float, 0, 240, lo_open=True), default=30.0)
    s.add_argument("--mode", default="frames", choices=["frames", "tiles"])
    s.add_argument("--no-depth", action="store_true",
                   help="frames without depth: the headset corrects head rotation only, not parallax")
    s.add_argument("--no-reuse", action="store_true",
                   help="render every pixel of every frame (by default a renderer reuses what its last frame shows)")
    s.add_argument("--foveation", default="off", choices=list(LEVELS),
                   help="fixed foveated rendering: full resolution about each lens centre, a coarser surround")
    s.add_argument("--dynamic-resolution", action="store_true",
                   help="hold --fps by coarsening the surround when the renderers fall behind")
    s.add_argument("--device", type=device, default="auto", help="the renderers' device (default: a GPU if any)")
    s.add_argument("--synthetic", type=bounded(float, 0, 60000), metavar="MS",
                   help="synthetic renderers instead of a scene")
    s.add_argument("--train-seconds", type=SECONDS, default=120.0,
                   help="training budget if the scene has no model")
    s.add_argument("--stop-after", type=SECONDS, help="stop after this many seconds (tests, demos)")
    s.add_argument("--start", type=start_spot, metavar="X,Y,Z,YAW,PITCH",
                   help="where viewers start (XR metres, radians); default: the scene's first clear training camera")
    s.set_defaults(run=cmd_up)

    s = sub.add_parser("align", help="correct where an SfM scene stands in the headset's world (no retraining)")
    s.add_argument("scene")
    s.add_argument("--camera-height", type=bounded(float, 0.05, 1000), metavar="M",
                   help="metres the photos were taken from above the floor (the floor reconstruct found)")
    s.add_argument("--metres-per-unit", type=bounded(float, 1e-6, 1e6), metavar="S",
                   help="the scene's scale, from a distance you know")
    s.add_argument("--translation", type=bounded(float, -1e4, 1e4), nargs=3, default=(0.0, 0.0, 0.0),
                   metavar=("X", "Y", "Z"), help="move the XR origin here (metres, in the found frame)")
    s.add_argument("--yaw", type=bounded(float, -360, 360), default=0.0, metavar="DEG",
                   help="turn the XR frame about +y")
    s.add_argument("--report", help=REPORT_HELP)
    s.set_defaults(run=cmd_align)

    s = sub.add_parser("export", help="export the trained field to ONNX (render with onnxruntime, no torch)")
    s.add_argument("scene")
    s.set_defaults(run=cmd_export)

    s = sub.add_parser("eval", help="PSNR, SSIM and LPIPS on held-out views")
    s.add_argument("scene")
    s.add_argument("--split", default="test")
    s.add_argument("--limit", type=COUNT, default=None, help="only the first N views")
    s.add_argument("--max-side", type=bounded(int, 16, 8192), default=None)
    s.add_argument("--device", type=device, default="auto")
    s.add_argument("--save", help="folder for each view's render and its truth | render | error image")
    s.set_defaults(run=cmd_eval)
    return p


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["encoder"]:
        from instantxr.encoder.__main__ import main as encoder_main

        return encoder_main(argv[1:])
    args = build_parser().parse_args(argv)
    from .artifact import ArtifactError
    from .assets.gltf import AssetError

    try:
        args.run(args)
    except (ArtifactError, AssetError) as e:  # every expected failure: one line, and the Job's report
        msg = f"instantxr {args.command}: error: {e}"
        print(msg, file=sys.stderr)
        if getattr(args, "report", None):
            try:
                Path(args.report).write_text(msg)  # the Job's termination message says why
            except OSError:
                pass
        return 2
    except KeyboardInterrupt:
        print(f"instantxr {args.command}: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
