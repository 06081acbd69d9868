"""Inputs from where they are (`instantxr fetch`): an http(s) archive checked against its sha256, a local
archive, or a folder, unpacked into a folder of their own.

The output folder is written beside itself and renamed into place, with a marker saying what it was
made from, so an interrupted fetch leaves nothing half-done and a repeated one (same source, same
checksum) does nothing. Archives (.tar, .tar.gz/.tgz, .zip) may not write outside their folder, hold
links or devices, or unpack to more than a limit.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tarfile
import urllib.request
import zipfile
from pathlib import Path, PurePosixPath

from .artifact import ArtifactError

MAX_BYTES = 20 << 30  # an archive, and what it unpacks to
MARKER = ".fetched.json"
IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg"}


def is_url(source: str) -> bool:
    return source.startswith(("http://", "https://"))


def download(url: str, dst: Path, max_bytes: int = MAX_BYTES, timeout: float = 60.0) -> str:
    """Stream url to dst; returns its sha256. Refuses more than max_bytes."""
    h = hashlib.sha256()
    n = 0
    try:
        with urllib.request.urlopen(url, timeout=timeout) as r, open(dst, "wb") as f:
            while chunk := r.read(1 << 20):
                n += len(chunk)
                if n > max_bytes:
                    raise ArtifactError(f"{url}: larger than the {max_bytes >> 20} MiB limit")
                h.update(chunk)
                f.write(chunk)
    except OSError as e:  # URLError, HTTPError, timeouts
        raise ArtifactError(f"{url}: download failed ({e})") from e
    return h.hexdigest()


def sha256_of(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            h.update(chunk)
    return h.hexdigest()


def _safe_member(name: str, where: str) -> None:
    p = PurePosixPath(name)
    if p.is_absolute() or ".." in p.parts or name.startswith("\\") or ":" in p.parts[0]:
        raise ArtifactError(f"{where}: member {name!r} would be written outside the folder")


def extract(archive: Path, dst: Path, max_bytes: int = MAX_BYTES) -> None:
    """Unpack a .tar(.gz) or .zip into dst, refusing escapes, links, devices and bombs."""
    where = archive.name
    dst.mkdir(parents=True, exist_ok=True)
    if zipfile.is_zipfile(archive):
        with zipfile.ZipFile(archive) as z:
            infos = z.infolist()
            for i in infos:
                _safe_member(i.filename, where)
                if (i.external_attr >> 16) & 0o170000 == 0o120000:
                    raise ArtifactError(f"{where}: member {i.filename!r} is a symbolic link")
            if sum(i.file_size for i in infos) > max_bytes:
                raise ArtifactError(f"{where}: unpacks to more than {max_bytes >> 20} MiB")
            z.extractall(dst)
        return
    try:
        with tarfile.open(archive) as t:
            members = t.getmembers()
            for m in members:
                _safe_member(m.name, where)
                if not (m.isfile() or m.isdir()):
                    raise ArtifactError(f"{where}: member {m.name!r} is not a plain file or folder")
            if sum(m.size for m in members) > max_bytes:
                raise ArtifactError(f"{where}: unpacks to more than {max_bytes >> 20} MiB")
            if hasattr(tarfile, "data_filter"):
                t.extractall(dst, filter="data")
            else:  # Python before 3.11.4 (Debian bookworm's, in the images): what the data filter does, by hand
                for m in members:
                    m.mode = 0o755 if m.isdir() or m.mode & 0o100 else 0o644
                    m.uid, m.gid, m.uname, m.gname = os.getuid(), os.getgid(), "", ""
                t.extractall(dst, members)
    except tarfile.TarError as e:
        raise ArtifactError(f"{where}: not a tar or zip archive ({e})") from e


def _single_root(folder: Path) -> Path:
    """An archive of one top folder (room/images/...) is that folder."""
    items = [p for p in folder.iterdir() if not p.name.startswith(".")]
    return items[0] if len(items) == 1 and items[0].is_dir() else folder


def count_images(folder: Path) -> int:
    return sum(1 for p in folder.rglob("*") if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())


def fetch(source: str, out: Path, sha256: str | None = None, max_bytes: int = MAX_BYTES) -> dict:
    """Make `out` hold what `source` holds. Returns a report: images found, bytes fetched, skipped."""
    out = Path(out)
    want = {"source": source, "sha256": sha256}
    marker = out / MARKER
    if marker.is_file():
        try:
            if json.loads(marker.read_text()) == want:
                return {"photos": count_images(out), "skipped": True}
        except (OSError, ValueError):
            pass
    if is_url(source) and not sha256:
        raise ArtifactError(f"{source}: a download needs --sha256 (what the archive must hash to)")
    part = out.with_name(out.name + ".part")
    shutil.rmtree(part, ignore_errors=True)
    part.mkdir(parents=True)
    try:
        nbytes = 0
        if is_url(source) or Path(source).is_file():
            archive = part / ".archive"
            if is_url(source):
                got = download(source, archive, max_bytes)
            else:
                shutil.copyfile(source, archive)
                got = sha256_of(archive)
            if sha256 and got != sha256.lower():
                raise ArtifactError(f"{source}: sha256 is {got}, expected {sha256}")
            nbytes = archive.stat().st_size
            extract(archive, part / "content", max_bytes)
            archive.unlink()
            root = _single_root(part / "content")
        elif Path(source).is_dir():
            shutil.copytree(source, part / "content", symlinks=False)
            root = part / "content"
        else:
            raise ArtifactError(f"{source}: no such file, folder or http(s) URL")
        n = count_images(root)
        if n == 0:
            raise ArtifactError(f"{source}: no photos (.png, .jpg) in it")
        shutil.rmtree(out, ignore_errors=True)
        root.rename(out)
        (out / MARKER).write_text(json.dumps(want))
    finally:
        shutil.rmtree(part, ignore_errors=True)
    return {"photos": n, "bytes": nbytes, "skipped": False}
