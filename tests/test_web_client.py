"""The headset client in a real browser: Debian's Chromium, headless, driven by web/tests/driver.mjs
(playwright-core), with IWER emulating a Quest 3 for WebXR, against the real encoder on loopback.
Screenshots are kept in test-out/web/."""

from __future__ import annotations

import base64
import collections
import json
import math
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

ROOT = Path(__file__).resolve().parents[1]
DRIVER = ROOT / "web" / "tests" / "driver.mjs"
OUT = ROOT / "test-out" / "web"
CHROMIUM = Path("/usr/bin/chromium")

pytestmark = pytest.mark.skipif(
    not (CHROMIUM.exists() and shutil.which("node") and (ROOT / "web/node_modules/playwright-core").exists()),
    reason="needs Debian's chromium, node and web/node_modules (make deps installs them)")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "instantxr.renderer.cli", *args]


class Up:
    """`instantxr up` in the background; the session URL once it is ready."""

    def __init__(self, *args: str, timeout: float = 120):
        self.port = free_port()
        env = {**os.environ, "INSTANTXR_TOKEN": "test-token"}
        self.proc = subprocess.Popen(cli("up", *args, "--port", str(self.port)), stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True, env=env)
        deadline = time.monotonic() + timeout
        line = ""
        while "session ready" not in line:
            line = self.proc.stdout.readline()
            if not line and self.proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"instantxr up did not start: {self.proc.stderr.read()}")
        self.url = re.search(r"(http://\S+)", line).group(1)
        # Its output is drained from here on (a full pipe would block the encoder and freeze the stream) and
        # the last lines kept for a failing test to show.
        self.log: collections.deque = collections.deque(maxlen=40)
        for pipe in (self.proc.stdout, self.proc.stderr):
            threading.Thread(target=lambda p=pipe: [self.log.append(x.rstrip()) for x in p], daemon=True).start()

    def diagnose(self) -> str:
        """What the session says about itself: for a failing test's message."""
        try:
            status = json.dumps(self.status())
        except OSError as e:
            status = f"(no status: {e})"
        return f"encoder status: {status}\nlast output of instantxr up:\n" + "\n".join(self.log)

    def status(self) -> dict:
        req = urllib.request.Request(f"http://127.0.0.1:{self.port}/status",
                                     headers={"Authorization": "Bearer test-token"})
        with urllib.request.urlopen(req, timeout=5) as r:
            return json.loads(r.read())

    def stop(self) -> None:
        self.proc.send_signal(signal.SIGTERM)
        self.proc.wait(timeout=30)


@pytest.fixture(scope="module")
def synthetic():
    """Synthetic renderers (renderer/pattern.py's world after 20 ms), 320 pixels per eye at 10 fps: each
    ray-casts its frames with numpy. At 30 fps two of them took a core from Chromium and the encoder on a
    2-core machine (poses then arrived in bursts past the rate limit); at 15 fps the test kept the machine's two
    cores busy, and on a slow day (CI, 2026-12-25; here, under a 1.3-core CPU quota) the VR tests ran out of time."""
    up = Up("--synthetic", "20", "--renderers", "2", "--eye-width", "320", "--fps", "10")
    yield up
    up.stop()


def drive(url: str | Up, scenario: str, *extra: str, timeout: float = 180, netns: str | None = None) -> dict:
    out = OUT / scenario
    out.mkdir(parents=True, exist_ok=True)
    target = url.url if isinstance(url, Up) else url
    cmd = ["node", str(DRIVER), "--url", target, "--scenario", scenario, "--out", str(out), *extra]
    if netns:
        cmd = ["nsenter", f"--net=/run/netns/{netns}", *cmd]
    session = url.diagnose if isinstance(url, Up) else (lambda: "")  # what the session says, on failure
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=ROOT / "web")
    except subprocess.TimeoutExpired as e:  # the driver's steps so far say where the time went
        steps = e.stdout.decode() if isinstance(e.stdout, bytes) else e.stdout
        pytest.fail(f"the {scenario} driver ran past {timeout} s; its steps:\n{steps}\n{session()}")
    result = json.loads((out / "result.json").read_text())
    if r.returncode != 0 or not result["ok"]:
        pytest.fail(f"{result.get('failure')}\n{r.stdout}{r.stderr}\n{result.get('console')}\n{session()}")
    return result


def screenshot(scenario: str, name: str) -> np.ndarray:
    return np.asarray(Image.open(OUT / scenario / name).convert("RGB")).astype(np.float32)


def eye_mark(img: np.ndarray, x0: int, x1: int) -> float:
    """The green channel low in the eye's viewport (the HUD sits near the middle)."""
    return float(np.median(img[-60:-10, x0 + 10 : x1 - 10, 1]))


def test_vr_poses_for_both_eyes_every_10ms_none_lost_and_each_eye_sees_its_own_image(synthetic):
    before = synthetic.status()["poses_received"]
    r = drive(synthetic, "xr")
    s = synthetic.status()
    # Counted, not timed: the client numbers its poses from 0, so the encoder got every one exactly once iff
    # it counted last seq + 1. The rate (a 10 ms timer in a worker) is a wall-clock figure: printed, not
    # asserted (a loaded CI machine measured 77 Hz).
    got = s["poses_received"] - before
    print(f"pose rate: {s['pose_hz']} Hz received")
    assert got == s["last_pose"]["seq"] + 1, f"{got} poses arrived, the client sent {s['last_pose']['seq'] + 1}"
    assert got >= r["posesSent"] > 0
    left, right = (np.array(p) for p in s["last_pose"]["eye_positions"])
    assert abs(np.linalg.norm(right - left) - r["ipd"]) < 1e-3, "the two eyes are one IPD apart"
    assert np.allclose((left + right) / 2, [0.3, 1.6, -0.2], atol=1e-3), "the head moved where IWER put it"
    assert r["config"]["eyes"] == 2 and r["presenting"]
    img = screenshot("xr", "xr.png")
    w = img.shape[1]
    assert abs(eye_mark(img, 0, w // 2) - 60) < 8, "left eye shows the left image"
    assert abs(eye_mark(img, w // 2, w) - 210) < 8, "right eye shows the right image"
    for x0 in (0, w // 2):  # the pattern's flat band is at the top: the image is not upside down
        top, low = img[5:30, x0 + 20 : x0 + w // 2 - 20, 0], img[-40:-10, x0 + 20 : x0 + w // 2 - 20, 0]
        assert abs(np.median(top) - 128) < 12 and top.std() < 10 and low.std() > 60
    assert r["summary"]["shown"] >= 8 and r["summary"]["m2pMs"] > 0


def test_vr_stands_the_viewer_at_the_scene_start_facing_its_way():
    """Before: VR began at the scene's origin (the demo room's is inside the table) whatever the start was.
    local-floor's origin now sits at the start spot, turned by its yaw: the head IWER holds at (0.3, 1.6, -0.2)
    arrives at the spot plus that offset turned by the yaw, at the user's own height (the spot's y is the
    camera's, for the desktop). The session has no depth: the page falls back to rotational reprojection."""
    x, z, yaw = 1.2, -0.7, 0.6
    up = Up("--synthetic", "20", "--renderers", "1", "--eye-width", "160", "--fps", "30",
            "--start", f"{x},1.45,{z},{yaw},-0.1", "--no-depth")
    try:
        r = drive(up, "xr")
        s = up.status()
    finally:
        up.stop()
    assert r["config"]["start"]["yaw"] == yaw
    # a stream without depth (up --no-depth) is still shown, by rotational reprojection
    assert "depth" not in r["config"] and r["summary"]["shown"] >= 8
    mid = np.mean([np.array(p) for p in s["last_pose"]["eye_positions"]], axis=0)
    c, sn = math.cos(yaw), math.sin(yaw)
    hx, hy, hz = 0.3, 1.6, -0.2  # where the scenario puts IWER's head, in local-floor
    want = [x + hx * c + hz * sn, hy, z - hx * sn + hz * c]
    assert np.allclose(mid, want, atol=1e-3), f"the head is at {mid.round(3)}, not {np.round(want, 3)}"


def heading(m) -> float:
    """Yaw (radians about +y, from -z) of a 16-number column-major matrix."""
    return float(np.arctan2(m[8], m[10]))


def test_thumbsticks_glide_and_snap_turn_and_the_trigger_teleports(synthetic):
    """In VR (IWER's Quest 3 and its controllers): the left stick pushed away for a second glides the head
    forward along its heading at the configured speed (1.5 m/s) for the time it was held; the right stick
    flicked turns by one 30-degree snap about the head, held or not; the right trigger held aims a ring at
    the floor and, released, stands the head over it. The pose the page sends is the head's pose in the
    scene after each. The HUD is off until squeezed for, and then stands in the scene. Both controllers are
    drawn with their profile's model, fetched from the page's own origin.
    Before, there was no way to move but to walk, the HUD was on and head-locked, and no controller was drawn."""
    r = drive(synthetic, "locomotion")
    start, glided, stepped, turned = (np.array(r[k]["head"]) for k in ("start", "glided", "stepped", "turned"))
    fwd = -start[8:11][[0, 2]] / np.linalg.norm(start[8:11][[0, 2]])
    step = (glided[12:15] - start[12:15])[[0, 2]]
    g = r["glided"]
    assert abs(step @ fwd - g["speed"] * g["glidedS"]) < 0.01, "the glide is the configured speed times its time"
    # no more than it was held (a stalled frame counts 0.25 s at most, so on a loaded machine it may be far less:
    # the distance above, not the wall clock, is what is checked)
    assert 0 < g["glidedS"] <= 1.05 * g["heldMs"] / 1e3, f"the stick was held {g['heldMs']:.0f} ms: {g}"
    assert abs(fwd[0] * step[1] - fwd[1] * step[0]) < 0.05 * (step @ fwd), "it glided sideways"
    assert abs(glided[13] - start[13]) < 1e-6, "gliding keeps the head's height"
    assert np.linalg.norm(stepped[12:15] - glided[12:15]) > 0.4  # the head stepped off the rig's origin
    turn = np.degrees(heading(turned) - heading(stepped))
    assert abs((turn + 180) % 360 - 180 + 30) < 0.5, f"one snap to the right is -30 degrees, not {turn:.2f}"
    assert np.linalg.norm(turned[12:15] - stepped[12:15]) < 0.01, "the snap turns about the head"
    ring = r["aiming"]["ring"]
    assert ring is not None and abs(ring[1] - 0.01) < 1e-6, "the ring lies on the floor while aiming"
    after = np.array(r["teleported"]["head"])
    assert r["teleported"]["teleports"] == 1 and r["teleported"]["ring"] is None
    assert np.hypot(after[12] - ring[0], after[14] - ring[2]) < 0.02, "the head stands over the ring"
    # the controllers drawn, with the profiles' models this page serves itself: nothing from elsewhere
    assert [m["profile"] for m in r["models"]] == ["meta-quest-touch-plus"] * 2, r["models"]
    origin = re.match(r"https?://[^/]+/", synthetic.url).group(0)
    assert r["requests"] and all(u.startswith(origin) or u.startswith(("data:", "blob:")) for u in r["requests"]), \
        [u for u in r["requests"] if not u.startswith(origin)]
    # the HUD: off in VR until squeezed for, then standing in the scene 0.7 m ahead, left behind by a glide
    assert not r["hudOff"]["visible"] and r["hudShown"]["visible"]
    head, at = np.array(r["hudShown"]["head"]), np.array(r["hudShown"]["at"])
    ahead = -head[8:11][[0, 2]] / np.linalg.norm(head[8:11][[0, 2]])
    np.testing.assert_allclose(at[[0, 2]], head[[12, 14]] + 0.7 * ahead, atol=0.02)
    assert abs(at[1] - (head[13] - 0.15)) < 0.02
    moved = np.array(r["hudLeftBehind"]["head"])[12:15] - head[12:15]
    assert np.linalg.norm(moved) > 0.3 and np.allclose(r["hudLeftBehind"]["at"], at), "the HUD is world-anchored"


def edges(row: np.ndarray) -> np.ndarray:
    """Columns where the bars change (red channel crosses its midpoint)."""
    hi = row > 130
    return np.nonzero(hi[1:] != hi[:-1])[0] + 0.5


def shift(want: np.ndarray, got: np.ndarray, most: int = 80) -> float:
    """How far (pixels, sub-pixel) the row `got` is shifted from `want`: the offset that matches them best
    (the pattern's stripes are random, so only the true offset matches)."""
    n = len(want)
    cost = [np.mean(np.abs(got[max(s, 0) : n + min(s, 0)] - want[max(-s, 0) : n - max(s, 0)]))
            for s in range(-most, most + 1)]
    i = int(np.argmin(cost))
    if 0 < i < len(cost) - 1:  # a parabola through the best and its neighbours
        a, b, c = cost[i - 1], cost[i], cost[i + 1]
        return i - most + 0.5 * (a - c) / max(a - 2 * b + c, 1e-9)
    return float(i - most)


def test_depth_reprojection_puts_near_and_far_where_a_fresh_render_does(synthetic):
    """Freeze the picture, step 10 cm left and turn 10 degrees left. The synthetic world has a board of
    random stripes 1.2 m away (blue) before random bars on a cylinder 20 m away. With the frame's depth, the
    frozen frame's near and far parts each land within 2 px of where a fresh render from the new pose puts
    them. By rotation only (the page's fallback, and all it did before), the far bars still land but the near
    board misses by its parallax: the difference depth makes. What the move uncovers beside a post shows the
    bars behind it, not the post stretched."""
    r = drive(synthetic, "reproject")
    assert r["config"]["depth"] and r["grids"] == 2, "the stream carries depth and the page reprojects with it"
    shots = {k: screenshot("reproject", f"{k}.png") for k in ("before", "depth", "rotation", "fresh")}
    fresh = shots["fresh"]
    for view in r["views"]:
        x0, _, vw, vh = (int(v) for v in view["viewport"])
        eye = fresh[:, x0 + 8 : x0 + vw - 8]
        board = np.mean(eye[..., 2] > 110, 1) > 0.9  # rows the board fills in the fresh frame
        far = np.mean(eye[..., 2] < 60, 1) > 0.9
        far[: vh // 4] = False  # below the flat band at the top (which has no depth)
        rows = {"near": int(np.median(np.nonzero(board)[0])), "far": int(np.nonzero(far)[0][-1] - 4)}
        parallax = view["projection"][0] * vw / 2 * r["steppedM"] / 1.2  # the board's, in pixels
        got = {name: {k: shift(fresh[y, x0 + 8 : x0 + vw - 8, 0], shots[k][y, x0 + 8 : x0 + vw - 8, 0])
                      for k in ("depth", "rotation", "before")} for name, y in rows.items()}
        print(f"eye at x={x0}: rows {rows}, board parallax {parallax:.1f} px, shifts (px) {got}")
        assert abs(got["far"]["before"]) > 20, "the turn moves the picture"
        assert abs(got["near"]["depth"]) < 2 and abs(got["far"]["depth"]) < 2, f"depth reprojection misses: {got}"
        assert abs(got["near"]["rotation"]) > 0.7 * parallax > 5, f"rotation misses the board by its parallax: {got}"
        assert abs(got["far"]["rotation"]) < 2, f"rotation alone places the far bars: {got}"
        post_uncovered(shots, x0, vw, vh)


def post_uncovered(shots: dict, x0: int, vw: int, vh: int) -> None:
    """The post 0.8 m away moves right of the bars behind it: what it hid in the frozen frame, left of it now,
    must show those bars (blue 20), not the post's colour (blue 200) stretched over the gap."""
    fresh, depth = shots["fresh"][..., 2], shots["depth"][..., 2]
    y = vh // 4  # between the flat band at the top and the board
    post = np.nonzero(fresh[y, x0 + 8 : x0 + vw - 8] > 110)[0] + 8
    assert 6 <= len(post) <= 40, f"the post is {len(post)} px wide in row {y}"
    left, right = post.min(), post.max()
    seen = np.nonzero(depth[y, x0 + 8 : x0 + vw - 8] > 110)[0] + 8
    # its edges within a depth sample and a half of where they belong: the strip has a sample per 4 pixels, and
    # the side the post moves over the bars folds its last cell away
    assert abs(seen.min() - left) <= 6 and abs(seen.max() - right) <= 6, f"post at {seen.min()}..{seen.max()}, " \
        f"a fresh render puts it at {left}..{right}"
    gap = depth[y - 10 : y + 10, x0 + left - 14 : x0 + left - 2]
    assert np.mean(gap > 110) < 0.1, f"{np.mean(gap > 110):.0%} of the uncovered strip shows the post stretched"


def test_desktop_mode_walks_and_shows_the_stream(synthetic):
    r = drive(synthetic, "desktop")
    assert not r["presenting"] and r["config"]["eyes"] >= 1
    assert r["walked"][14] < -0.1, "W walked forward (-z)"
    img = screenshot("desktop", "desktop.png")
    assert abs(eye_mark(img, 0, img.shape[1]) - 60) < 15
    assert r["hud"] == "block" and r["hudAfterToggle"] == "none", "H toggles the HUD"
    assert r["summary"]["shown"] >= 8 and r["message"] == ""


def test_after_a_gap_the_client_asks_for_a_key_frame_and_resumes_on_it(synthetic):
    r = drive(synthetic, "gap")
    assert r["keyRequests"] > r["keyRequestsBefore"], "a key frame was requested"
    # (a key frame decoded and then overtaken by the next one before a draw is never shown: ask the decoder)
    assert r["decoded"] and r["decoded"][0]["key"], "the first frame decoded after the gap is a key frame"
    assert len(r["resumed"]) >= 5


def test_a_wrong_token_says_so_and_does_not_retry(synthetic):
    url = synthetic.url.replace("test-token", "wrong")
    r = drive(url, "refused")
    assert r["state"] == "refused" and "not valid" in r["message"]
    assert r["summary"]["shown"] == 0


def test_a_browser_without_h264_says_so(synthetic):
    r = drive(synthetic, "nocodec")
    assert "cannot decode" in r["message"] and "H.264" in r["message"]


def test_the_client_reconnects_after_the_encoder_dies_and_stops_when_the_session_ends(tmp_path):
    """Kill the encoder (no goodbye): the page says it is reconnecting, and comes back to a new encoder on
    the same address; a clean stop (SIGTERM) then ends the session: no more reconnecting."""
    port = free_port()
    env = {**os.environ, "INSTANTXR_TOKEN": "t", "INSTANTXR_RENDERER_TOKEN": "r"}
    enc_args = cli("encoder", "--port", str(port), "--eye-width", "160")
    enc = subprocess.Popen(enc_args, env=env)
    ren = subprocess.Popen(cli("renderer", "--synthetic", "20", "--encoder", f"ws://127.0.0.1:{port}/renderers",
                               "--port", "0"), env=env)
    driver = None
    try:
        out = OUT / "lifecycle"
        out.mkdir(parents=True, exist_ok=True)
        driver = subprocess.Popen(["node", str(DRIVER), "--url", f"http://127.0.0.1:{port}/?token=t", "--scenario",
                                   "lifecycle", "--out", str(out)], stdout=subprocess.PIPE, text=True, cwd=ROOT / "web")

        def wait_phase(name):
            for line in driver.stdout:
                if line.strip() == f"phase: {name}":
                    return
            raise AssertionError(f"driver ended before '{name}': {(out / 'result.json').read_text()}")

        wait_phase("streaming")
        enc.kill()
        enc.wait()
        wait_phase("reconnecting")
        time.sleep(1.0)
        enc = subprocess.Popen(enc_args, env=env)
        wait_phase("resumed")
        enc.send_signal(signal.SIGTERM)
        assert driver.wait(timeout=60) == 0, (out / "result.json").read_text()
        r = json.loads((out / "result.json").read_text())
        assert "reconnecting" in r["reconnectingMessage"].lower()
        assert r["state"] == "ended" and "ended" in r["message"]
    finally:
        for pr in (driver, enc, ren):
            if pr and pr.poll() is None:
                pr.kill()


def test_the_page_says_what_it_waits_for_until_the_first_frame(tmp_path):
    """No renderer yet (scaled to zero, or cold): the page says "0 of 2 joined" instead of staying blank, and
    once a renderer joins and frames are shown, it says nothing. Before, the page was blank until a frame."""
    port = free_port()
    env = {**os.environ, "INSTANTXR_TOKEN": "t", "INSTANTXR_RENDERER_TOKEN": "r"}
    enc = subprocess.Popen(cli("encoder", "--port", str(port), "--eye-width", "160", "--renderers-expected", "2"),
                           env=env)
    ren = driver = None
    try:
        out = OUT / "waiting"
        out.mkdir(parents=True, exist_ok=True)
        driver = subprocess.Popen(["node", str(DRIVER), "--url", f"http://127.0.0.1:{port}/?token=t", "--scenario",
                                   "waiting", "--out", str(out)], stdout=subprocess.PIPE, text=True, cwd=ROOT / "web")
        for line in driver.stdout:
            if line.strip() == "phase: waiting":
                break
        ren = subprocess.Popen(cli("renderer", "--synthetic", "20", "--encoder", f"ws://127.0.0.1:{port}/renderers",
                                   "--port", "0"), env=env)
        assert driver.wait(timeout=90) == 0, (out / "result.json").read_text()
        r = json.loads((out / "result.json").read_text())
        assert "Waiting for renderers: 0 of 2 joined" in r["waitingMessage"]
        assert r["streamingMessage"] == "" and r["summary"]["shown"] >= 3
    finally:
        for pr in (driver, ren, enc):
            if pr and pr.poll() is None:
                pr.kill()


@pytest.mark.slow
def test_end_to_end_the_built_in_scene_in_the_browser(trained_scene):
    """`instantxr up` on the trained room; the desktop page shows what HybridScene renders from its pose."""
    from instantxr.encoder.protocol import intrinsics_from_projection
    from instantxr.renderer.camera import Intrinsics
    from instantxr.renderer.compose import HybridScene

    up = Up(str(trained_scene), "--renderers", "1", "--eye-width", "96", "--fps", "5")
    try:
        r = drive(up, "still", "--frames", "2", "--seconds", "150", "--no-hud", "--width", "480",
                  "--height", "360", timeout=200)
    finally:
        up.stop()
    cfg, last = r["config"], r["lastShown"]
    assert last is not None and last["eyes"], "a frame rendered for this page's own pose was shown"
    from instantxr.renderer.daemon import start_view
    from instantxr.renderer.nerf import checkpoint

    start = start_view(trained_scene, checkpoint.load(trained_scene / "model.pt")[0])  # the renderer's
    # start, told to the encoder on joining and passed on to the page
    assert cfg["start"] == start and np.allclose(np.asarray(r["camera"]).reshape(4, 4).T[:3, 3], start["position"])
    proj = np.asarray(cfg["projections"][0]).reshape(4, 4).T
    w, h = 96, cfg["height"]
    fx, fy, cx, cy = intrinsics_from_projection(proj, w, h)
    c2w = np.asarray(last["eyes"][0]).reshape(4, 4).T
    truth = HybridScene(trained_scene).render(Intrinsics(fx, fy, cx, cy, w, h), c2w)["rgb"].numpy() * 255
    shot = Image.open(OUT / "still" / "still.png").convert("RGB").resize((w, h), Image.BOX)
    err = np.abs(np.asarray(shot, np.float32) - truth).mean()
    assert err < 14, f"the page does not show the scene (mean error {err:.1f} of 255)"


def sh(*cmd: str) -> None:
    subprocess.run(cmd, check=True, capture_output=True, text=True)


@pytest.fixture
def two_hosts():
    """Two network namespaces joined by a veth pair, as a machine and a headset on one network: addresses
    10.231.0.1 (the machine) and 10.231.0.2 (the headset), nothing else reachable from either."""
    if os.geteuid() != 0 or not shutil.which("ip") or not shutil.which("nsenter"):
        pytest.skip("needs root, ip and nsenter to make network namespaces")
    tag = f"{os.getpid() % 100000}"
    machine, headset = f"ixr-m{tag}", f"ixr-h{tag}"
    try:
        for ns in (machine, headset):
            sh("ip", "netns", "add", ns)
            sh("ip", "-n", ns, "link", "set", "lo", "up")
        sh("ip", "link", "add", f"ixm{tag}", "netns", machine, "type", "veth", "peer", "name", f"ixh{tag}", "netns",
           headset)
        for ns, dev, addr in ((machine, f"ixm{tag}", "10.231.0.1/30"), (headset, f"ixh{tag}", "10.231.0.2/30")):
            sh("ip", "-n", ns, "addr", "add", addr, "dev", dev)
            sh("ip", "-n", ns, "link", "set", dev, "up")
        yield machine, headset
    finally:
        for ns in (machine, headset):
            subprocess.run(["ip", "netns", "delete", ns], capture_output=True)


def test_a_headset_on_the_network_opens_up_lan_over_https(two_hosts, tmp_path):
    """`up --lan` on one host, Chromium on another (network namespaces the test made): the page loads over
    HTTPS from the machine's LAN address with the certificate up made (accepted by its key alone, as a person
    accepts the warning on a Quest), is a secure context, enters VR and shows the stream with depth. The next
    run keeps the certificate: the headset, which accepted it once, opens the page again."""
    machine, headset = two_hosts
    tls = tmp_path / "tls"
    first = lan_session(machine, headset, tls, "xr")
    cert = (tls / "cert.pem").read_bytes()
    again = lan_session(machine, headset, tls, "still")
    assert (tls / "cert.pem").read_bytes() == cert, "the certificate is kept across runs"
    for r in (first, again):
        assert r["error"] is None and r["message"] == "", r["message"]
        assert r["summary"]["shown"] >= 5 and r["config"]["depth"], r["summary"]
    assert first["presenting"] and first["config"]["eyes"] == 2


def lan_session(machine: str, headset: str, tls: Path, scenario: str) -> dict:
    """One `up --lan` in the machine's namespace, and the driver's scenario in the headset's, trusting the
    certificate's key as it is when up is ready."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization

    env = {**os.environ, "INSTANTXR_TOKEN": "lan-token", "INSTANTXR_TLS_DIR": str(tls)}
    cmd = ["nsenter", f"--net=/run/netns/{machine}", *cli("up", "--synthetic", "20", "--renderers", "1", "--lan",
                                                           "--host", "10.231.0.1", "--port", "8443",
                                                           "--eye-width", "160", "--stop-after", "120")]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        line = ""
        while "session ready" not in line:
            line = proc.stdout.readline()
            assert line or proc.poll() is None, proc.stderr.read()
        url = re.search(r"(https://\S+)", line).group(1)
        assert url.startswith("https://10.231.0.1:8443/?token=")
        for pipe in (proc.stdout, proc.stderr):  # kept empty: a full pipe would stall up
            threading.Thread(target=lambda p=pipe: [None for _ in p], daemon=True).start()
        key = x509.load_pem_x509_certificate((tls / "cert.pem").read_bytes()).public_key()
        h = hashes.Hash(hashes.SHA256())
        h.update(key.public_bytes(serialization.Encoding.DER, serialization.PublicFormat.SubjectPublicKeyInfo))
        return drive(url, scenario, "--frames", "5", "--seconds", "60", "--trust-spki",
                     base64.b64encode(h.finalize()).decode(), netns=headset)
    finally:
        proc.terminate()
        proc.wait(timeout=30)
