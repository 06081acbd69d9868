"""`up --lan`'s pieces: the kept certificate, the names it covers, and a QR code a camera can read."""

import datetime
import ipaddress
import stat

import numpy as np
from cryptography import x509

from instantxr.encoder import lan

NAMES = ["127.0.0.1", "192.168.1.20", "localhost", "studio"]


def sans(cert_path):
    cert = x509.load_pem_x509_certificate(cert_path.read_bytes())
    alt = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    return cert, alt.get_values_for_type(x509.DNSName), alt.get_values_for_type(x509.IPAddress)


def test_a_certificate_is_made_once_for_every_name_and_kept(tmp_path):
    cert, key = lan.certificate(tmp_path, NAMES)
    c, dns, ips = sans(cert)
    assert sorted(dns) == ["localhost", "studio"]
    assert sorted(ips) == [ipaddress.ip_address("127.0.0.1"), ipaddress.ip_address("192.168.1.20")]
    assert stat.S_IMODE(key.stat().st_mode) == 0o600, "the private key is its owner's alone"
    assert c.not_valid_after_utc - c.not_valid_before_utc <= datetime.timedelta(days=398)
    first = cert.read_bytes()
    lan.certificate(tmp_path, NAMES)
    assert cert.read_bytes() == first, "a valid certificate is kept (the headset trusted it once)"
    lan.certificate(tmp_path, ["localhost"])
    assert cert.read_bytes() == first, "a subset of its names is covered"


def test_a_new_address_or_an_expiring_certificate_gets_a_new_one(tmp_path):
    cert, _ = lan.certificate(tmp_path, NAMES)
    first = cert.read_bytes()
    lan.certificate(tmp_path, [*NAMES, "10.0.0.7"])  # another network
    second = cert.read_bytes()
    assert second != first and ipaddress.ip_address("10.0.0.7") in sans(cert)[2]
    later = datetime.datetime.now(datetime.UTC) + datetime.timedelta(days=lan.DAYS)
    lan.certificate(tmp_path, NAMES, now=later)
    assert cert.read_bytes() != second
    (tmp_path / "cert.pem").write_text("not a certificate")
    lan.certificate(tmp_path, NAMES)
    assert sans(cert)[1]


def modules(text: str) -> np.ndarray:
    """The terminal drawing back to modules (True: a block drawn, two rows per line of text)."""
    top = {" ": 0, "▀": 1, "▄": 0, "█": 1}
    bottom = {" ": 0, "▀": 0, "▄": 1, "█": 1}
    lines = [ln for ln in text.splitlines() if ln.strip("\n")]
    rows = []
    for ln in lines:
        rows.append([top[ch] for ch in ln])
        rows.append([bottom[ch] for ch in ln])
    width = max(len(r) for r in rows)
    return np.array([r + [0] * (width - len(r)) for r in rows], dtype=bool)


def test_the_qr_code_reads_back_as_the_url():
    import cv2

    url = "https://192.168.1.20:8080/?token=Zm9vYmFyYmF6cXV4cXV1eA"
    drawn = modules(lan.qr_code(url))
    for image in (~drawn, drawn):  # a terminal draws light modules as blocks or dark ones, by its colours
        big = np.kron(image.astype(np.uint8) * 255, np.ones((8, 8), np.uint8))
        big = np.pad(big, 32, constant_values=255)
        text, _, _ = cv2.QRCodeDetector().detectAndDecode(big)
        if text:
            break
    assert text == url


def test_a_folder_others_can_enter_or_a_planted_pair_is_not_trusted(tmp_path):
    """Anyone who could plant a key in the folder could read the session: a folder open to others is refused
    (one line, no traceback), and a pair whose key is not the certificate's is made again."""
    import pytest

    shared = tmp_path / "shared"
    shared.mkdir(mode=0o777)
    shared.chmod(0o777)
    with pytest.raises(SystemExit, match="no one else can read"):
        lan.certificate(shared, NAMES)
    mine = tmp_path / "mine"
    cert, key = lan.certificate(mine, NAMES)
    other_key, _ = lan.self_signed(NAMES, datetime.datetime.now(datetime.UTC))
    key.write_bytes(other_key)  # a key that is not the certificate's (a crash between the two writes)
    first = cert.read_bytes()
    lan.certificate(mine, NAMES)
    assert cert.read_bytes() != first, "a mismatched pair is not kept"
