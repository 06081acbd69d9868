"""Inputs from where they are (`instantxr fetch`): an http(s) archive checked against its sha256, a local
archive, or a folder, unpacked into a folder of their own.

The output folder is written beside itself and renamed into place, with a marker saying what it was
made from, so an interrupted fetch leaves nothing half-done and a repeated one (same source, same
checksum) does nothing. Archives (.tar, .tar.gz/.tgz, .zip) may not write outside their folder, hold
links or devices, unpack to more than a limit (in bytes, in files, and in proportion to their size).

A URL comes from a Scene's spec, so fetching it must not turn the Job into a way into the cluster: every
hop (redirects are followed by hand, 5 at most, never to another scheme) is resolved first and refused if
any of its addresses is loopback, link-local (cloud metadata at 169.254.169.254), multicast or reserved,
or private unless `allow_private` (an in-cluster object store); the connection then goes to the address
that was checked, so DNS cannot answer differently the second time. Whatever goes wrong after connecting
gets one message: a Scene's status must not tell a closed port from a non-HTTP one or a 404.
"""

from __future__ import annotations

import hashlib
import http.client
import ipaddress
import json
import os
import shutil
import socket
import ssl
import tarfile
import time
import zipfile
import zlib
from pathlib import Path, PurePosixPath
from urllib.parse import urljoin, urlsplit

from .artifact import ArtifactError

MAX_BYTES = 20 << 30  # an archive, and what it unpacks to
MAX_FILES = 50_000  # members of an archive
MAX_RATIO = 100  # unpacked bytes per archive byte (photos barely compress: a bomb compresses 1000x)
MAX_REDIRECTS = 5
DEADLINE_S = 1800.0  # a whole download, however slowly the server drips
MARKER = ".fetched.json"
IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg"}
_CGNAT = ipaddress.ip_network("100.64.0.0/10")


def is_url(source: str) -> bool:
    return source.startswith(("http://", "https://"))


def address_refused(ip: str, allow_private: bool) -> str | None:
    """Why a download may not connect to `ip`, or None when it may."""
    a = ipaddress.ip_address(ip)
    if isinstance(a, ipaddress.IPv6Address) and a.ipv4_mapped:
        a = a.ipv4_mapped
    if a.is_loopback or a.is_link_local or a.is_multicast or a.is_unspecified or a.is_reserved:
        return f"{a} is a loopback, link-local, multicast or reserved address"
    if (a.is_private or a in _CGNAT) and not allow_private:
        return f"{a} is a private address (the chart's fetch.allowPrivateNetworks allows them)"
    return None


def _resolve(host: str, port: int, allow_private: bool, where: str) -> str:
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except (OSError, UnicodeError):
        raise ArtifactError(f"{where}: the host {host!r} does not resolve") from None
    ips = [i[4][0] for i in infos]
    for ip in ips:  # every address: a name that also resolves inward is refused
        if why := address_refused(ip, allow_private):
            raise ArtifactError(f"{where}: refused: {host} resolves to {why}")
    return ips[0]


class _Pinned(http.client.HTTPConnection):
    """HTTP to the address that was checked, whatever the name resolves to now."""

    def __init__(self, host, port, ip, timeout):
        super().__init__(host, port, timeout=timeout)
        self.ip = ip

    def connect(self):
        self.sock = self.raw = socket.create_connection((self.ip, self.port), self.timeout)


class _PinnedTLS(http.client.HTTPSConnection):
    def __init__(self, host, port, ip, timeout):
        super().__init__(host, port, timeout=timeout, context=ssl.create_default_context())
        self.ip = ip

    def connect(self):
        sock = socket.create_connection((self.ip, self.port), self.timeout)
        self.sock = self.raw = self._context.wrap_socket(sock, server_hostname=self.host)


def download(url: str, dst: Path, max_bytes: int = MAX_BYTES, timeout: float = 30.0, deadline: float = DEADLINE_S,
             allow_private: bool = False) -> str:
    """Stream url to dst; returns its sha256. Refuses more than max_bytes, or taking longer than `deadline`."""
    end = time.monotonic() + deadline
    scheme = urlsplit(url).scheme
    for _ in range(MAX_REDIRECTS + 1):
        u = urlsplit(url)
        if u.scheme != scheme or u.scheme not in ("http", "https") or not u.hostname:
            raise ArtifactError(f"{url}: refused: only http(s), and a redirect may not change the scheme")
        try:
            port = u.port or (443 if u.scheme == "https" else 80)
        except ValueError:
            raise ArtifactError(f"{url}: not a valid URL") from None
        ip = _resolve(u.hostname, port, allow_private, url)
        conn = (_PinnedTLS if u.scheme == "https" else _Pinned)(u.hostname, port, ip, min(timeout, deadline))
        try:
            conn.request("GET", (u.path or "/") + (f"?{u.query}" if u.query else ""),
                         headers={"User-Agent": "instantxr-fetch", "Accept-Encoding": "identity"})
            r = conn.getresponse()
            if r.status in (301, 302, 303, 307, 308) and r.getheader("Location"):
                url = urljoin(url, r.getheader("Location"))
                continue
            if r.status != 200:
                raise OSError("not 200")
            return _save(r, conn, dst, max_bytes, timeout, end, url)
        except ArtifactError:
            raise
        except (OSError, http.client.HTTPException, ValueError):
            raise ArtifactError(f"{url}: download failed (no HTTP 200 answer)") from None
        finally:
            conn.close()
    raise ArtifactError(f"{url}: more than {MAX_REDIRECTS} redirects")


def _save(r, conn, dst: Path, max_bytes: int, timeout: float, end: float, url: str) -> str:
    h, n = hashlib.sha256(), 0
    with open(dst, "wb") as f:
        while True:
            left = end - time.monotonic()
            if left <= 0:
                raise ArtifactError(f"{url}: the download took longer than its deadline")
            conn.raw.settimeout(min(timeout, left))  # a server dripping a byte at a time still ends
            try:
                chunk = r.read1(1 << 20)
            except TimeoutError:
                if time.monotonic() < end:
                    raise
                raise ArtifactError(f"{url}: the download took longer than its deadline") from None
            if not chunk:
                return h.hexdigest()
            n += len(chunk)
            if n > max_bytes:
                raise ArtifactError(f"{url}: larger than the {max_bytes >> 20} MiB limit")
            h.update(chunk)
            f.write(chunk)


def sha256_of(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            h.update(chunk)
    return h.hexdigest()


def _safe_member(name: str, where: str) -> None:
    p = PurePosixPath(name)
    if not p.parts or p.is_absolute() or ".." in p.parts or name.startswith("\\") or ":" in p.parts[0]:
        raise ArtifactError(f"{where}: member {name!r} would be written outside the folder")


def _check_sizes(sizes: list[int], archive: Path, max_bytes: int) -> None:
    where, total = archive.name, sum(sizes)
    if len(sizes) > MAX_FILES:
        raise ArtifactError(f"{where}: {len(sizes)} members, more than {MAX_FILES}")
    limit = min(max_bytes, MAX_RATIO * archive.stat().st_size + (64 << 20))
    if total > limit:
        raise ArtifactError(f"{where}: unpacks to {_mib(total)}, more than its limit of {_mib(limit)} "
                            f"({MAX_RATIO}x its size, {_mib(max_bytes)} at most)")


def _mib(n: int) -> str:
    return f"{n / (1 << 20):.3g} MiB"


def extract(archive: Path, dst: Path, max_bytes: int = MAX_BYTES) -> None:
    """Unpack a .tar(.gz) or .zip into dst, refusing escapes, links, devices and bombs."""
    where = archive.name
    dst.mkdir(parents=True, exist_ok=True)
    if zipfile.is_zipfile(archive):
        try:
            with zipfile.ZipFile(archive) as z:
                infos = z.infolist()
                for i in infos:
                    _safe_member(i.filename, where)
                    if (i.external_attr >> 16) & 0o170000 == 0o120000:
                        raise ArtifactError(f"{where}: member {i.filename!r} is a symbolic link")
                _check_sizes([i.file_size for i in infos], archive, max_bytes)
                z.extractall(dst)
        except (zipfile.BadZipFile, zlib.error, EOFError, NotImplementedError) as e:
            raise ArtifactError(f"{where}: a corrupt zip archive ({e})") from None
        return
    try:
        with tarfile.open(archive) as t:
            members = t.getmembers()
            for m in members:
                _safe_member(m.name, where)
                if not (m.isfile() or m.isdir()):
                    raise ArtifactError(f"{where}: member {m.name!r} is not a plain file or folder")
            _check_sizes([m.size for m in members], archive, max_bytes)
            if hasattr(tarfile, "data_filter"):
                t.extractall(dst, filter="data")
            else:  # Python before 3.11.4 (Debian bookworm's, in the images): what the data filter does, by hand
                for m in members:
                    m.mode = 0o755 if m.isdir() or m.mode & 0o100 else 0o644
                    m.uid, m.gid, m.uname, m.gname = os.getuid(), os.getgid(), "", ""
                t.extractall(dst, members)
    except (tarfile.TarError, zlib.error, EOFError) as e:
        raise ArtifactError(f"{where}: not a tar or zip archive, or a corrupt one ({e})") from None


def _single_root(folder: Path) -> Path:
    """An archive of one top folder (room/images/...) is that folder."""
    items = [p for p in folder.iterdir() if not p.name.startswith(".")]
    return items[0] if len(items) == 1 and items[0].is_dir() else folder


def count_images(folder: Path) -> int:
    return sum(1 for p in folder.rglob("*") if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())


def fetch(source: str, out: Path, sha256: str | None = None, max_bytes: int = MAX_BYTES,
          allow_private: bool = False) -> dict:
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
                got = download(source, archive, max_bytes, allow_private=allow_private)
            else:
                shutil.copyfile(source, archive)
                got = sha256_of(archive)
            if sha256 and got != sha256.lower():  # not what came back: that would say what is behind a URL
                raise ArtifactError(f"{source}: what was fetched does not hash to the expected sha256 {sha256}")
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
