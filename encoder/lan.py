"""A session a headset on the local network can open (`instantxr up --lan`).

WebXR and WebCodecs need a secure context, and beyond localhost that means HTTPS. So the session is served
with a certificate made on first run and kept (one self-signed certificate per machine, for its names and LAN
address; the headset's browser asks once to trust it), its LAN address is found, and its URL is shown as a QR
code for the headset to open. `cryptography` makes the certificate and `segno` the QR code, both well kept.
"""

from __future__ import annotations

import datetime
import io
import ipaddress
import os
import socket
import stat
import tempfile
from pathlib import Path

DAYS = 397  # the longest validity browsers accept for a server certificate
TLS_DIR_ENV = "INSTANTXR_TLS_DIR"


def tls_dir() -> Path:
    return Path(os.environ.get(TLS_DIR_ENV) or Path.home() / ".config" / "instantxr" / "tls")


def lan_address() -> str:
    """This machine's address on the network a headset would share with it: the source address of its route
    to a private address. A UDP socket's connect() only picks the route; nothing is sent. 127.0.0.1 when
    there is no such route."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.connect(("10.254.254.254", 9))
            return s.getsockname()[0]
        except OSError:
            return "127.0.0.1"


def names_for(address: str) -> list[str]:
    """The names a certificate must carry for the session URL and localhost (adb reverse) to be valid."""
    return sorted({"localhost", "127.0.0.1", address, socket.gethostname()})


def certificate(folder: Path, names: list[str], now: datetime.datetime | None = None) -> tuple[Path, Path]:
    """cert.pem and key.pem in `folder`: the kept pair when it is this user's own, matches, and is valid for
    every name for at least another day; else a new self-signed one. The folder must be a real directory only
    this user can enter (anyone who could plant a key there could read the session). -> (cert, key)"""
    cert_path, key_path = folder / "cert.pem", folder / "key.pem"
    now = now or datetime.datetime.now(datetime.UTC)
    folder.mkdir(parents=True, exist_ok=True, mode=0o700)
    check_private(folder, directory=True)
    if kept_covers(cert_path, key_path, names, now):
        return cert_path, key_path
    key_pem, cert_pem = self_signed(names, now)
    write_private(folder, key_path, key_pem)
    write_private(folder, cert_path, cert_pem)
    return cert_path, key_path


def check_private(path: Path, directory: bool) -> None:
    """Refuse a path that is a symlink, not this user's, or open to others (one line, no traceback)."""
    st = path.lstat()
    kind_ok = stat.S_ISDIR(st.st_mode) if directory else stat.S_ISREG(st.st_mode)
    if not kind_ok or st.st_uid != os.getuid() or st.st_mode & 0o077:
        raise SystemExit(f"instantxr up: {path} must be a {'folder' if directory else 'file'} of this user's "
                         f"that no one else can read (mode {stat.S_IMODE(st.st_mode):o}); fix it or set "
                         f"{TLS_DIR_ENV} to another")


def kept_covers(cert_path: Path, key_path: Path, names: list[str], now: datetime.datetime) -> bool:
    from cryptography import x509
    from cryptography.hazmat.primitives import serialization

    if not (cert_path.is_file() and key_path.is_file()):
        return False
    try:
        check_private(key_path, directory=False)
        cert = x509.load_pem_x509_certificate(cert_path.read_bytes())
        key = serialization.load_pem_private_key(key_path.read_bytes(), password=None)
        sans = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    except (OSError, ValueError, TypeError, SystemExit, x509.ExtensionNotFound):
        return False  # unreadable, not ours, or not a pair: made again
    pem = serialization.PublicFormat.SubjectPublicKeyInfo
    same = cert.public_key().public_bytes(serialization.Encoding.PEM, pem) == key.public_key().public_bytes(
        serialization.Encoding.PEM, pem)
    have = set(sans.get_values_for_type(x509.DNSName)) | {str(a) for a in sans.get_values_for_type(x509.IPAddress)}
    return same and set(names) <= have and cert.not_valid_after_utc > now + datetime.timedelta(days=1)


def self_signed(names: list[str], now: datetime.datetime) -> tuple[bytes, bytes]:
    """(key PEM, certificate PEM): an EC P-256 key, a certificate for `names` (IP addresses as IP SANs)."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    key = ec.generate_private_key(ec.SECP256R1())
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, f"InstantXR on {socket.gethostname()}")])
    alt = []
    for n in names:
        try:
            alt.append(x509.IPAddress(ipaddress.ip_address(n)))
        except ValueError:
            alt.append(x509.DNSName(n))
    cert = (x509.CertificateBuilder().subject_name(subject).issuer_name(subject).public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5))
            .not_valid_after(now + datetime.timedelta(days=DAYS))
            .add_extension(x509.SubjectAlternativeName(alt), critical=False)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH]), critical=False)
            .sign(key, hashes.SHA256()))
    key_pem = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                serialization.NoEncryption())
    return key_pem, cert.public_bytes(serialization.Encoding.PEM)


def write_private(folder: Path, path: Path, data: bytes) -> None:
    """Write a file only its owner can read: a fresh temporary file (never a symlink someone left), renamed."""
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".tls-")  # O_EXCL, mode 0600
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def qr_code(url: str) -> str:
    """The URL as a QR code drawn with block characters, for a terminal."""
    import segno

    out = io.StringIO()
    segno.make(url, error="l").terminal(out=out, compact=True)
    return out.getvalue()
