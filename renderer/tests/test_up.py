"""End to end on this machine: `instantxr up` with the trained room, a client, real H.264 frames of the scene."""

import asyncio
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
from aiohttp import ClientSession, WSMsgType

from instantxr.encoder import protocol as p
from instantxr.encoder.video import H264Decoder
from instantxr.renderer.artifact import read_transforms
from instantxr.renderer.camera import Intrinsics, gl_projection
from instantxr.renderer.compose import HybridScene


def col(m) -> list:
    return np.asarray(m).T.reshape(-1).tolist()


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def watch(url: str, token: str, k, c2w, n: int, ssl=True) -> list:
    """A viewer of both eyes at c2w: hello, then poses at up to 100 Hz until n video packets have come
    (a budget of 6000 poses, not a time window)."""
    proj = col(gl_projection(k, 0.05, 100.0))
    eyes = [{"viewport": [0, 0, k.w, k.h], "projection": proj}] * 2
    got = []
    async with ClientSession() as http, http.ws_connect(url, ssl=ssl) as ws:
        await ws.send_str(json.dumps({"type": "hello", "version": 1, "token": token, "eyes": eyes}))
        for seq in range(6000):
            await ws.send_str(json.dumps({"type": "pose", "seq": seq, "t": seq * 10.0, "eyes": [col(c2w)] * 2}))
            try:
                msg = await ws.receive(timeout=0.01)
            except TimeoutError:
                continue
            if msg.type == WSMsgType.BINARY:
                got.append(p.decode_video(msg.data))
            if len(got) >= n:
                break
    return got


def test_up_streams_the_scene(trained_scene):
    poses = read_transforms(trained_scene / "transforms.json")
    k = poses.intrinsics.scaled(64, 48)
    c2w = poses.frames[0].c2w  # the room's XR transform is the identity: scene units are metres
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "instantxr.renderer.cli", "up", str(trained_scene),
                             "--renderers", "2", "--eye-width", "64", "--fps", "10", "--port", str(port),
                             "--stop-after", "60"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = ""
        while "session ready" not in line:
            line = proc.stdout.readline()
            assert line or proc.poll() is None, proc.stderr.read()
        token = re.search(r"token=([\w-]+)", line).group(1)

        packets = asyncio.run(watch(f"ws://127.0.0.1:{port}/session", token, k, c2w, 8))
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    assert proc.returncode == 0, proc.stderr.read()
    # Said while it watched, or (a fast stream, 8 packets within up's one look a second) when up stopped.
    assert re.search(r"up: a viewer joined \([01] watching\)", proc.stdout.read())
    assert len(packets) >= 8
    dec = H264Decoder()
    frame = [f for pk in packets for f in dec.decode(pk[4])][-1]
    truth = (HybridScene(trained_scene).render(k, c2w)["rgb"].numpy() * 255).astype(np.float32)
    for half in (frame[:, :64], frame[:, 64:]):
        err = np.abs(half.astype(np.float32) - truth).mean()
        assert err < 12, f"the stream does not show the scene (mean error {err:.1f} of 255)"


def test_tokens_never_reach_argv_or_the_encoders_log():
    """Random URL-safe tokens start with '-' one time in 64 (taken for an option once, when they were
    arguments); now they travel in the environment: no process's command line holds one, and the encoder's
    log does not either. Only `up` prints the page's URL with it, to the user who started it."""
    port = free_port()
    token = "-looks-like-an-option"
    pr = subprocess.Popen([sys.executable, "-m", "instantxr.renderer.cli", "up", "--synthetic", "5", "--renderers",
                           "1", "--port", str(port), "--stop-after", "2"], stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, text=True, env={**os.environ, "INSTANTXR_TOKEN": token})
    line = pr.stdout.readline()
    argvs = [Path(f"/proc/{c}/cmdline").read_bytes() for c in _children(pr.pid)]
    out, err = pr.communicate(timeout=120)
    assert pr.returncode == 0 and "session ready" in line, err
    assert f"token={token}" in line
    assert len(argvs) == 2 and not any(token.encode() in a for a in argvs), argvs
    assert token not in err, "the encoder or a renderer logged the token"


def _children(pid: int) -> list[int]:
    kids = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    return [int(k) for k in kids]


def test_up_lan_serves_https_with_a_kept_certificate(tmp_path):
    """`up --lan` (here held to loopback, as tests are): the page over HTTPS with a certificate it made and
    keeps, trusted by nothing but itself; a wss session that streams from a renderer joined over the plain
    loopback port; the URL's QR code and how to open it on a headset. Before, up served plain HTTP on
    127.0.0.1, where a headset cannot reach it and WebXR would not run beyond localhost anyway."""
    import ssl
    import urllib.error
    import urllib.request

    env = {**os.environ, "INSTANTXR_TLS_DIR": str(tmp_path / "tls")}
    port = free_port()
    args = [sys.executable, "-m", "instantxr.renderer.cli", "up", "--synthetic", "5", "--renderers", "1", "--lan",
            "--host", "127.0.0.1", "--port", str(port), "--eye-width", "64", "--fps", "10"]
    proc = subprocess.Popen([*args, "--stop-after", "60"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env)
    try:
        line = ""
        while "session ready" not in line:
            line = proc.stdout.readline()
            assert line or proc.poll() is None, proc.stderr.read()
        assert f"https://127.0.0.1:{port}/?token=" in line
        token = re.search(r"token=([\w-]+)", line).group(1)
        after = ""
        while "adb reverse" not in after and len(after) < 20_000:
            after += proc.stdout.readline()
        assert "█" in after and f"adb reverse tcp:{port} tcp:{port}" in after
        cert = tmp_path / "tls" / "cert.pem"
        trusted = ssl.create_default_context(cafile=str(cert))
        with urllib.request.urlopen(f"https://127.0.0.1:{port}/", context=trusted, timeout=10) as r:
            assert r.status == 200 and b"<html" in r.read().lower()
        try:
            urllib.request.urlopen(f"https://127.0.0.1:{port}/", timeout=10)
            raise AssertionError("a certificate nobody trusts was accepted")
        except urllib.error.URLError as e:
            assert isinstance(e.reason, ssl.SSLCertVerificationError)

        k = Intrinsics(60.0, 60.0, 32.0, 24.0, 64, 48)
        assert len(asyncio.run(watch(f"wss://127.0.0.1:{port}/session", token, k, np.eye(4), 3, trusted))) >= 3
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    first = cert.read_bytes()
    again = subprocess.run([*args, "--stop-after", "1"], capture_output=True, text=True, env=env, timeout=120)
    assert again.returncode == 0, again.stderr
    assert cert.read_bytes() == first, "the certificate is kept: the headset trusted it once"


def test_up_without_a_scene_or_with_half_a_certificate_says_so_in_one_line():
    """Before, `instantxr up` with no scene ended in a TypeError traceback."""
    for args, says in ((["up"], "give a scene artifact"),
                       (["up", "--synthetic", "5", "--cert", "c.pem"], "--cert and --key go together")):
        r = subprocess.run([sys.executable, "-m", "instantxr.renderer.cli", *args], capture_output=True, text=True,
                           timeout=60)
        assert r.returncode != 0 and says in r.stderr and "Traceback" not in r.stderr, r.stderr
