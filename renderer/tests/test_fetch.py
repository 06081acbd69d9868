"""`instantxr fetch` and `instantxr asset sync`: what the operator's fetch and assets Jobs run. Real HTTP on
loopback, real archives, hostile ones included."""

import functools
import hashlib
import http.server
import io
import json
import os
import subprocess
import sys
import tarfile
import threading
import zipfile
from pathlib import Path

import pytest

from instantxr.renderer.artifact import ArtifactError
from instantxr.renderer.assets.placement import read_placements
from instantxr.renderer.assets.sync import sync
from instantxr.renderer.fetch import fetch


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    """A loopback HTTP server over a folder; yields (folder, base URL)."""
    root = tmp_path_factory.mktemp("www")
    handler = functools.partial(http.server.SimpleHTTPRequestHandler, directory=str(root))
    handler.log_message = lambda *a: None
    srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    yield root, f"http://127.0.0.1:{srv.server_address[1]}"
    srv.shutdown()


def tar_of(folder: Path, dst: Path, top: str = "room") -> str:
    with tarfile.open(dst, "w:gz") as t:
        t.add(folder, arcname=top)
    return hashlib.sha256(dst.read_bytes()).hexdigest()


def test_an_archive_is_fetched_checked_and_not_fetched_twice(served, example_photos, tmp_path):
    root, base = served
    sha = tar_of(example_photos, root / "room.tar.gz")
    out = tmp_path / "photos"
    r = fetch(f"{base}/room.tar.gz", out, sha)
    assert r["photos"] == 24 and not r["skipped"] and r["bytes"] > 0
    assert (out / "images").is_dir() and (out / "transforms.json").is_file(), "the archive's top folder is unwrapped"
    assert fetch(f"{base}/room.tar.gz", out, sha)["skipped"]
    with pytest.raises(ArtifactError, match="sha256 is"):
        fetch(f"{base}/room.tar.gz", tmp_path / "other", "0" * 64)
    assert not (tmp_path / "other").exists() and not (tmp_path / "other.part").exists(), "nothing half-done is left"
    with pytest.raises(ArtifactError, match="needs --sha256"):
        fetch(f"{base}/room.tar.gz", tmp_path / "x")
    with pytest.raises(ArtifactError, match="download failed"):
        fetch(f"{base}/missing.tar.gz", tmp_path / "x", sha)


def test_hostile_archives_are_refused(tmp_path):
    def tar_with(name, **kw):
        p = tmp_path / f"{len(list(tmp_path.iterdir()))}.tar"
        with tarfile.open(p, "w") as t:
            info = tarfile.TarInfo(name)
            for k, v in kw.items():
                setattr(info, k, v)
            data = b"x" * info.size
            t.addfile(info, io.BytesIO(data) if info.type == tarfile.REGTYPE else None)
        return p

    cases = [(tar_with("../evil.png", size=3), "outside the folder"),
             (tar_with("/etc/evil.png", size=3), "outside the folder"),
             (tar_with("link.png", type=tarfile.SYMTYPE, linkname="/etc/passwd"), "not a plain file"),
             (tar_with("dev", type=tarfile.CHRTYPE), "not a plain file")]
    z = tmp_path / "evil.zip"
    with zipfile.ZipFile(z, "w") as f:
        f.writestr("../../evil.png", b"x")
    cases.append((z, "outside the folder"))
    junk = tmp_path / "junk.tar.gz"
    junk.write_bytes(b"not an archive at all")
    cases.append((junk, "not a tar or zip"))
    for archive, why in cases:
        with pytest.raises(ArtifactError, match=why):
            fetch(str(archive), tmp_path / "out")
    assert not (tmp_path.parent / "evil.png").exists()


def test_folders_and_zips_and_a_size_limit(example_photos, tmp_path):
    assert fetch(str(example_photos), tmp_path / "copy")["photos"] == 24
    z = tmp_path / "room.zip"
    with zipfile.ZipFile(z, "w") as f:
        for p in (example_photos / "images").iterdir():
            f.write(p, f"images/{p.name}")
    assert fetch(str(z), tmp_path / "unzipped")["photos"] == 24
    with pytest.raises(ArtifactError, match="unpacks to more than"):
        fetch(str(z), tmp_path / "small", max_bytes=1000)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ArtifactError, match="no photos"):
        fetch(str(empty), tmp_path / "none")


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "instantxr.renderer.cli", *args], capture_output=True, text=True)


def test_the_cli_reports_results_and_errors_for_the_job_termination_message(served, example_photos, tmp_path):
    root, base = served
    sha = tar_of(example_photos, root / "r2.tar.gz")
    rep = tmp_path / "report"
    r = run_cli("fetch", f"{base}/r2.tar.gz", "--sha256", sha, "--out", str(tmp_path / "p"), "--report", str(rep))
    assert r.returncode == 0, r.stderr
    assert json.loads(rep.read_text())["photos"] == 24
    r = run_cli("fetch", f"{base}/r2.tar.gz", "--sha256", "1" * 64, "--out", str(tmp_path / "q"), "--report", str(rep))
    assert r.returncode == 2 and "sha256 is" in rep.read_text() and rep.read_text().startswith("instantxr fetch: error")
    bare = tmp_path / "bare"
    (bare / "images").mkdir(parents=True)
    for p in sorted((example_photos / "images").iterdir())[:3]:
        (bare / "images" / p.name).write_bytes(p.read_bytes())
    r = run_cli("reconstruct", str(bare), str(tmp_path / "s"), "--require-poses", "--report", str(rep))
    assert r.returncode == 2 and "should carry its poses" in rep.read_text()


def test_asset_sync_places_exactly_the_list_and_a_bad_model_changes_nothing(served, example_scene, example_photos,
                                                                           tmp_path):
    import shutil

    root, base = served
    scene = tmp_path / "scene"
    shutil.copytree(example_scene, scene)
    shutil.copyfile(example_photos / "assets" / "cube.glb", root / "cube.glb")
    spec = [{"name": "cube", "source": f"{base}/cube.glb", "transform": {"translation": [0, 0.74, 0], "scale": 0.5}},
            {"name": "local", "source": "photos/assets/cube.glb"}]
    placed = sync(scene, spec, example_photos)
    got = {p.name: p for p in read_placements(scene)}
    assert [p.name for p in placed] == ["cube", "local"] and set(got) == {"cube", "local"}
    assert got["cube"].translation == (0.0, 0.74, 0.0) and got["cube"].scale == (0.5, 0.5, 0.5)
    assert (scene / got["cube"].source).is_file()

    (root / "broken.glb").write_bytes(b"glTF" + b"\0" * 40)
    for bad, why in [([{"name": "b", "source": f"{base}/broken.glb"}], "'b'"),
                     ([{"name": "e", "source": "photos/../../etc/passwd.glb"}], "photos/PATH"),
                     ([{"name": "g", "source": f"{base}/model.gltf"}], "must be one .glb"),
                     ([{"name": "a", "source": "x.glb"}, {"name": "a", "source": "y.glb"}], "unique")]:
        with pytest.raises(ArtifactError, match=why):
            sync(scene, bad, example_photos)
    assert {p.name for p in read_placements(scene)} == {"cube", "local"}, "a failed sync keeps the last layout"
    assert sync(scene, [], example_photos) == [] and read_placements(scene) == []


@pytest.mark.parametrize("data_filter", [True, False], ids=["python-with-data-filter", "python-3.11.2"])
def test_tar_modes_are_tamed_with_or_without_the_data_filter(example_photos, tmp_path, monkeypatch, data_filter):
    """The images' Python (Debian bookworm's 3.11.2) has no tarfile data filter: the first end-to-end run's fetch
    Job died there with a TypeError. Both paths must unpack plain readable files with no set-uid bits."""
    if not data_filter:
        monkeypatch.delattr(tarfile, "data_filter", raising=False)
    archive = tmp_path / "room.tar"
    with tarfile.open(archive, "w") as t:
        t.add(example_photos / "images", "images")
        info = tarfile.TarInfo("images/setuid.png")
        data = (example_photos / "images").joinpath(sorted(p.name for p in (example_photos / "images").iterdir())[0])
        info.size, info.mode, info.uid, info.uname = data.stat().st_size, 0o4777, 4242, "nobody-here"
        t.addfile(info, data.open("rb"))
    got = fetch(str(archive), tmp_path / "out")
    assert got["photos"] == 25
    out = next((tmp_path / "out").rglob("setuid.png"))
    assert out.stat().st_mode & 0o7777 in (0o755, 0o644), oct(out.stat().st_mode)
    assert out.stat().st_uid == os.getuid()
