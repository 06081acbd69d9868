"""`make bench-sfm`: structure from motion on real and made photo sets, this code beside an older revision.

Each set goes through `instantxr reconstruct` (forced to SfM) as its own process, once with this checkout
and, given --before REV, once with that revision (a git worktree): photos registered, seconds, and where the
set has known poses, camera-centre and rotation error after a similarity alignment (SfM has no scale).

Sets: the built-in room (24 views, poses dropped), the room from 200 views with its photos' names shuffled
(room-200: above 150 photos, matched by retrieval), fox (its 50 photos without their transforms.json;
../shared/datasets), sceaux_castle (11 photos, no known poses), and mixed sets made from each (photos resized,
turned by EXIF orientation, turned for real, cropped: several cameras in one set).
Writes bench-out/sfm/results.json and sfm.png.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from PIL import Image

from ..artifact import IMAGE_SUFFIXES, Frame, Poses, read_transforms, write_transforms
from ..example import write_example
from . import machine
from .align import camera_centre_errors
from .nerf import DATASETS


def room(folder: Path) -> dict:
    write_example(folder / "given", n_views=24, width=320, height=240)
    shutil.copytree(folder / "given" / "images", folder / "photos")
    return {"photos": folder / "photos", "truth": folder / "given" / "transforms.json"}


def room_shuffled(folder: Path, n: int = 200) -> dict:
    """The room from n views, its photos renamed in a random order (name order says nothing of which photos
    overlap): more than exhaustive matching is given (150), so retrieval's pairs are what registers it."""
    write_example(folder / "given", n_views=n, width=320, height=240, seed=1)
    poses = read_transforms(folder / "given" / "transforms.json")
    order = np.random.default_rng(0).permutation(len(poses.frames))
    (folder / "photos").mkdir()
    frames = []
    for i, f in zip(order, poses.frames, strict=True):
        name = f"{i:04d}.png"
        shutil.copy(folder / "given" / f.file_path, folder / "photos" / name)
        frames.append(Frame(f"images/{name}", f.c2w))
    truth = folder / "truth" / "transforms.json"
    truth.parent.mkdir()
    write_transforms(truth, Poses(poses.intrinsics, frames))
    return {"photos": folder / "photos", "truth": truth}


def fox(folder: Path) -> dict:
    src = DATASETS / "fox"
    (folder / "photos").mkdir(parents=True)
    for p in sorted((src / "images").iterdir()):
        shutil.copy(p, folder / "photos" / p.name)
    return {"photos": folder / "photos", "truth": src / "transforms.json"}


def sceaux(folder: Path) -> dict:
    return {"photos": DATASETS / "sceaux_castle" / "images", "truth": None}


def mixed(folder: Path, src: Path, n: int) -> dict:
    """The first n photos of a set made into several cameras: every 3rd halved, every 4th stored turned with
    EXIF saying turn it back (one camera with the others), every 5th turned for real (a phone held the other
    way: a camera of its own), every 7th cropped to 3:4 (another)."""
    out = folder / "photos"
    out.mkdir(parents=True)
    for i, p in enumerate(sorted(p for p in src.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)[:n]):
        im = Image.open(p)
        if i % 3 == 2:
            im = im.resize((im.width // 2, im.height // 2), Image.Resampling.LANCZOS)
        exif = Image.Exif()
        if i % 4 == 3:  # stored turned; orientation 6 tells a viewer to turn it back
            im = im.transpose(Image.Transpose.ROTATE_90)
            exif[0x0112] = 6
        elif i % 5 == 4:
            im = im.transpose(Image.Transpose.ROTATE_270)
        elif i % 7 == 6:
            side = min(im.width, im.height)
            w, h = (side * 3 // 4, side) if im.height >= im.width else (side, side * 3 // 4)
            im = im.crop(((im.width - w) // 2, (im.height - h) // 2, (im.width + w) // 2, (im.height + h) // 2))
        im.save(out / p.name, quality=95, exif=exif)
    return {"photos": out, "truth": None}


def mixed_fox(folder: Path) -> dict:
    return {**mixed(folder, DATASETS / "fox" / "images", 20), "truth": DATASETS / "fox" / "transforms.json"}


def mixed_sceaux(folder: Path) -> dict:
    return mixed(folder, DATASETS / "sceaux_castle" / "images", 11)


SETS = {"room": room, "room-200": room_shuffled, "fox": fox, "sceaux": sceaux, "mixed-fox": mixed_fox,
        "mixed-sceaux": mixed_sceaux}


def package_root(rev: str | None, tmp: Path) -> Path:
    """A folder whose instantxr/ is this checkout, or a worktree of `rev`."""
    here = Path(__file__).resolve().parents[2]
    src = here
    if rev:
        src = tmp / "before"
        subprocess.run(["git", "-C", str(here), "worktree", "add", "--detach", "-q", str(src), rev], check=True)
    root = tmp / ("pkg-before" if rev else "pkg-now") / "instantxr"
    root.mkdir(parents=True)
    for part in ("renderer", "encoder"):
        (root / part).symlink_to(src / part)
    return root.parent


def run(root: Path, photos: Path, out: Path, max_side: int, matching: str) -> dict:
    env = {**os.environ, "PYTHONPATH": str(root)}
    t0 = time.perf_counter()
    how = [] if matching == "auto" else ["--matching", matching]
    r = subprocess.run([sys.executable, "-m", "instantxr.renderer.cli", "reconstruct", str(photos), str(out),
                        "--force-sfm", "--max-side", str(max_side), *how], capture_output=True, text=True, env=env,
                       cwd=root)
    seconds = time.perf_counter() - t0
    if r.returncode != 0:
        return {"ok": False, "seconds": seconds, "error": (r.stderr or r.stdout).strip().splitlines()[-1:]}
    scene = json.loads((out / "scene.json").read_text())  # the manifest's extra keys sit at its top level
    return {"ok": True, "seconds": seconds, "registered": scene.get("registered"), "photos": scene.get("photos"),
            "mapper": scene.get("mapper", "incremental"), "log": r.stdout.strip().splitlines()[-6:]}


def pose_error(out: Path, truth: Path | None) -> dict | None:
    if truth is None or not (out / "transforms.json").exists():
        return None
    name = lambda f: f.file_path.rsplit("/", 1)[-1]  # noqa: E731
    gt = {name(f): f.c2w for f in read_transforms(truth).frames}
    est = {name(f): f.c2w for f in read_transforms(out / "transforms.json").frames}
    common = sorted(set(gt) & set(est))
    if len(common) < 3:
        return None
    return camera_centre_errors(np.stack([est[n] for n in common]), np.stack([gt[n] for n in common]))


def plot(results: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.5))
    for i, code in enumerate(sorted({r["code"] for r in results})):
        rows = [r for r in results if r["code"] == code]
        x = np.arange(len(rows)) + 0.4 * i
        ax.bar(x, [100 * (r.get("registered") or 0) / max(r["n"], 1) for r in rows], 0.4, label=code)
        for xi, r in zip(x, rows, strict=True):
            ax.text(xi, 2, f"{r['seconds']:.0f}s", ha="center", fontsize=7, rotation=90)
    ax.set_xticks(np.arange(len(rows)) + 0.2, [r["set"] for r in rows])
    ax.set_ylabel("photos registered (%)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--out", default="bench-out/sfm")
    p.add_argument("--sets", default=",".join(SETS))
    p.add_argument("--before", default=None, help="also run this git revision (e.g. HEAD~3) on each set")
    p.add_argument("--max-side", type=int, default=800)
    p.add_argument("--matching", default="auto", help="comma list: each set runs with each (auto, exhaustive, "
                   "sequential, retrieval); --before runs auto only (older code knows no --matching)")
    a = p.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        codes = {"now": package_root(None, tmp)}
        if a.before:
            codes[f"before ({a.before})"] = package_root(a.before, tmp)
        try:
            for name in a.sets.split(","):
                if name != "room" and not DATASETS.exists():
                    print(f"{name}: skipped ({DATASETS} is absent)")
                    continue
                s = SETS[name](tmp / name)
                n = sum(1 for q in s["photos"].iterdir() if q.suffix.lower() in IMAGE_SUFFIXES)
                hows = a.matching.split(",")
                runs = [(c, r, m) for c, r in codes.items() for m in (hows if c == "now" else ["auto"])]
                for code, root, how in runs:  # side by side, one after the other (2 cores: never at once)
                    scene = tmp / name / f"scene-{len(results)}"
                    r = {"set": name, "code": code if how == "auto" else f"{code}, {how}", "n": n,
                         **run(root, s["photos"], scene, a.max_side, how)}
                    r["pose_error"] = pose_error(scene, s["truth"]) if r["ok"] else None
                    print(json.dumps({k: v for k, v in r.items() if k != "log"}), flush=True)
                    results.append(r)
        finally:
            if a.before:
                subprocess.run(["git", "worktree", "remove", "--force", str(tmp / "before")], check=False)
    (out / "results.json").write_text(json.dumps({"machine": machine.describe(), "results": results}, indent=1))
    plot(results, out / "sfm.png")
    print(f"wrote {out / 'results.json'} and {out / 'sfm.png'}")


if __name__ == "__main__":
    main()
