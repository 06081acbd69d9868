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

from instantxr.renderer import fetch as fetching
from instantxr.renderer.artifact import ArtifactError
from instantxr.renderer.assets.placement import read_placements
from instantxr.renderer.assets.sync import sync
from instantxr.renderer.fetch import address_refused, download, fetch


@pytest.fixture(autouse=True)
def loopback_is_the_test_server(monkeypatch):
    """Downloads refuse loopback addresses; these tests' servers are on 127.0.0.1 and nowhere else, so that
    one address is let through (everything else still goes through the real policy)."""
    real = fetching.address_refused
    monkeypatch.setattr(fetching, "address_refused",
                        lambda ip, allow_private: None if ip == "127.0.0.1" else real(ip, allow_private))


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
    with pytest.raises(ArtifactError, match="does not hash to the expected sha256 0000") as e:
        fetch(f"{base}/room.tar.gz", tmp_path / "other", "0" * 64)
    assert sha not in str(e.value), "what came back is never described"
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
    with pytest.raises(ArtifactError, match="unpacks to .* more than its limit"):
        fetch(str(z), tmp_path / "small", max_bytes=1000)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ArtifactError, match="no photos"):
        fetch(str(empty), tmp_path / "none")


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "instantxr.renderer.cli", *args], capture_output=True, text=True)


def run_in_process(*args) -> int:
    """The CLI in this process, so the test server's loopback address is let through."""
    from instantxr.renderer.cli import main

    return main(list(args))


def test_the_cli_reports_results_and_errors_for_the_job_termination_message(served, example_photos, tmp_path):
    root, base = served
    sha = tar_of(example_photos, root / "r2.tar.gz")
    rep = tmp_path / "report"
    assert run_in_process("fetch", f"{base}/r2.tar.gz", "--sha256", sha, "--out", str(tmp_path / "p"), "--report",
                          str(rep)) == 0
    assert json.loads(rep.read_text())["photos"] == 24
    assert run_in_process("fetch", f"{base}/r2.tar.gz", "--sha256", "1" * 64, "--out", str(tmp_path / "q"),
                          "--report", str(rep)) == 2
    assert "expected sha256" in rep.read_text() and rep.read_text().startswith("instantxr fetch: error")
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


# -- a URL from a Scene's spec must not become a way into the cluster ---------------------------------


@pytest.mark.parametrize("ip, private_ok", [("127.0.0.1", None), ("::1", None), ("::ffff:127.0.0.1", None),
                                            ("169.254.169.254", None), ("fe80::1", None), ("0.0.0.0", None),
                                            ("224.0.0.1", None), ("10.1.2.3", True), ("192.168.1.1", True),
                                            ("172.16.0.9", True), ("100.64.0.1", True), ("fd00::1", True)])
def test_the_address_policy(ip, private_ok):
    assert address_refused(ip, allow_private=False)
    assert (address_refused(ip, allow_private=True) is None) == bool(private_ok)
    assert address_refused("93.184.215.14", allow_private=False) is None


class Tricks(http.server.BaseHTTPRequestHandler):
    """Redirects anywhere, a server that drips, a 404."""

    def log_message(self, *a):
        pass

    def do_GET(self):
        targets = {"/metadata": "http://169.254.169.254/latest/meta-data/", "/ftp": "ftp://127.0.0.1/x",
                   "/inside": "http://10.0.0.7:9000/bucket/x", "/loop": "/loop"}
        if self.path in targets:
            self.send_response(302)
            self.send_header("Location", targets[self.path])
            self.end_headers()
        elif self.path == "/drip":
            self.send_response(200)
            self.send_header("Content-Length", "1000000")
            self.end_headers()
            try:
                while True:
                    self.wfile.write(b"x")
                    self.wfile.flush()
                    threading.Event().wait(0.3)
            except OSError:
                pass
        else:
            self.send_error(404)


@pytest.fixture(scope="module")
def tricks():
    srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Tricks)
    srv.daemon_threads = True
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    yield f"http://127.0.0.1:{srv.server_address[1]}"
    srv.shutdown()


@pytest.mark.parametrize("path, why", [("/metadata", "169.254.169.254 is a loopback, link-local"),
                                       ("/ftp", "only http"), ("/inside", "10.0.0.7 is a private address"),
                                       ("/loop", "more than 5 redirects")])
def test_every_redirect_hop_is_checked_before_connecting(tricks, tmp_path, path, why):
    """Before: fetch followed redirects anywhere (other internal ports, ftp://127.0.0.1, cloud metadata)."""
    with pytest.raises(ArtifactError, match=why):
        download(tricks + path, tmp_path / "x")


def test_failures_after_connecting_all_read_the_same(tricks, tmp_path):
    """Before: a refused port, a non-HTTP server (a traceback) and a 404 each read differently: a blind port
    scanner through the Scene's status."""
    import socket

    with socket.socket() as closed:  # a port nobody listens on
        closed.bind(("127.0.0.1", 0))
        refused = f"http://127.0.0.1:{closed.getsockname()[1]}/x"
    not_http = socket.create_server(("127.0.0.1", 0))
    threading.Thread(target=lambda: [c.sendall(b"SSH-2.0-OpenSSH\r\n") or c.close()
                                     for c, _ in iter(not_http.accept, None)], daemon=True).start()
    messages = []
    for url in (refused, f"http://127.0.0.1:{not_http.getsockname()[1]}/x", tricks + "/missing"):
        with pytest.raises(ArtifactError) as e:
            download(url, tmp_path / "x")
        messages.append(str(e.value).removeprefix(url))
    not_http.close()
    assert messages == [": download failed (no HTTP 200 answer)"] * 3


def test_a_dripping_server_meets_the_overall_deadline(tricks, tmp_path):
    """Before: the timeout was per read, so a byte every 5 s never timed out."""
    with pytest.raises(ArtifactError, match="longer than its deadline"):
        download(tricks + "/drip", tmp_path / "x", timeout=5.0, deadline=1.5)


def test_archive_bombs_by_ratio_and_by_file_count(tmp_path):
    """Before: 2.1 MB of tar unpacked to 2 GiB and 1.2 MB to 200k files (the only limit was 20 GiB)."""
    zeros = tmp_path / "zeros.tar.gz"
    with tarfile.open(zeros, "w:gz") as t:
        info = tarfile.TarInfo("zeros.png")
        info.size = 120 << 20
        t.addfile(info, io.BufferedReader(io.BytesIO(bytes(info.size))))
    with pytest.raises(ArtifactError, match=r"unpacks to 120 MiB, more than its limit of [\d.]+ MiB \(100x"):
        fetch(str(zeros), tmp_path / "a")
    many = tmp_path / "many.tar"
    with tarfile.open(many, "w") as t:
        for i in range(fetching.MAX_FILES + 1):
            t.addfile(tarfile.TarInfo(f"f{i}.png"))
    with pytest.raises(ArtifactError, match=f"{fetching.MAX_FILES + 1} members, more than"):
        fetch(str(many), tmp_path / "b")


def test_malformed_archives_get_one_line_errors(tmp_path, example_photos):
    """Before: an empty member name and a bad zip CRC were tracebacks."""
    empty_name = tmp_path / "empty.tar"
    with tarfile.open(empty_name, "w") as t:
        t.addfile(tarfile.TarInfo(""), io.BytesIO())
    with pytest.raises(ArtifactError, match="would be written outside"):
        fetch(str(empty_name), tmp_path / "a")
    bad_crc = tmp_path / "crc.zip"
    with zipfile.ZipFile(bad_crc, "w", zipfile.ZIP_STORED) as z:
        z.writestr("images/a.png", b"\x89PNG" + bytes(4000))
    data = bytearray(bad_crc.read_bytes())
    data[100] ^= 0xFF  # inside the member's bytes
    bad_crc.write_bytes(bytes(data))
    r = run_cli("fetch", str(bad_crc), "--out", str(tmp_path / "b"))
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0 and "corrupt zip" in r.stderr, r.stderr
