"""`instantxr up`: the whole session on one machine, without Kubernetes (the embedded default).

Starts the encoder and N renderer daemons as local processes (the same commands the
Kubernetes pods run), waits until the renderers have joined, prints the session URL, and
stops everything cleanly on Ctrl-C or SIGTERM.
"""

from __future__ import annotations

import http.client
import json
import os
import secrets
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

from .protocol import RENDERER_TOKEN_ENV, TOKEN_ENV


def _encoder(*args: str) -> list[str]:
    return [sys.executable, "-m", "instantxr.encoder", *args]


def _renderer(*args: str) -> list[str]:
    return [sys.executable, "-m", "instantxr.renderer.cli", "renderer", *args]


def wait_for(url: str, ok, timeout: float, procs: list[subprocess.Popen]) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for pr in procs:
            if pr.poll() is not None:
                raise RuntimeError(f"{pr.args[2]} exited with status {pr.returncode}")
        try:
            with urllib.request.urlopen(url, timeout=1) as r:
                s = json.loads(r.read())
                if ok(s):
                    return s
        except (OSError, ValueError):
            pass
        time.sleep(0.2)
    raise TimeoutError(f"{url}: not ready after {timeout:.0f} s")


def stop_all(procs: list[subprocess.Popen], grace: float = 10.0) -> None:
    """SIGTERM to every process still running, then SIGKILL to any that has not exited after `grace`."""
    for pr in procs:
        if pr.poll() is None:
            pr.terminate()
    for pr in procs:
        try:
            pr.wait(timeout=grace)
        except subprocess.TimeoutExpired:
            pr.kill()


class Watch:
    """What `up` says while the session runs: viewers joining and leaving (at once), and while any watch, the
    frame rate they get every few seconds. It reads the encoder's /status over loopback."""

    EVERY_S = 5.0

    def __init__(self, base: str, token: str, renderers: int, clock=time.monotonic, say=None):
        self.base, self.token, self.renderers, self.clock = base, token, renderers, clock
        self.say = say or (lambda text: print(text, flush=True))
        self.viewers, self.joined, self.told = 0, 0, clock()

    def status(self) -> dict | None:
        req = urllib.request.Request(f"{self.base}/status", headers={"Authorization": f"Bearer {self.token}"})
        try:
            with urllib.request.urlopen(req, timeout=1) as r:
                return json.loads(r.read())
        except (OSError, ValueError, http.client.HTTPException):  # a hiccup is passed over, never fatal
            return None

    def look(self, s: dict | None = None) -> None:
        s = s if s is not None else self.status()
        if s is None:
            return
        n, joined = s["clients"], s["viewers_joined"] - self.joined
        left = self.viewers + joined - n
        if joined:
            self.say(f"up: {'a viewer' if joined == 1 else f'{joined} viewers'} joined ({n} watching)")
        if left:
            self.say(f"up: {'a viewer' if left == 1 else f'{left} viewers'} left ({n} watching)")
        self.viewers, self.joined = n, s["viewers_joined"]
        if n and self.clock() - self.told >= self.EVERY_S:
            self.told = self.clock()
            p50 = s.get("latency_ms_p50")
            self.say(f"up: {n} watching, {s['renderers']}/{self.renderers} renderers, {s['delivered_fps']:.1f} fps "
                     f"delivered" + (f", {p50:.0f} ms from pose to packet (median)" if p50 is not None else ""))


def loopback_socket():
    """A TCP socket bound to a free loopback port, for the encoder to serve its renderers on."""
    import socket

    s = socket.socket()
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    s.bind(("127.0.0.1", 0))
    s.set_inheritable(True)
    return s


def up(scene: Path | None, renderers: int, host: str = "127.0.0.1", port: int = 8080, eye_width: int = 640,
       fps: float = 30.0, mode: str = "frames", synthetic_ms: float | None = None,
       device: str = "auto", ready_timeout: float = 120.0, on_ready=None, stop_after: float | None = None,
       start: str | None = None, tls: tuple[str, str] | None = None, url_host: str | None = None,
       session_flags: tuple[str, ...] = ()) -> int:
    """Run until interrupted (or for stop_after seconds); returns the exit status: 1 when a process died.
    The session token is $INSTANTXR_TOKEN or a new random one; both tokens reach the children through
    their environment (argv is visible to every user of the machine). With `tls` (cert, key) the page is
    served over HTTPS on host:port, and the renderers join over plain HTTP on a loopback port of their own.
    session_flags: the encoder's options for how frames are made (--no-depth, --foveation LEVEL ...)."""
    token = os.environ.get(TOKEN_ENV) or secrets.token_urlsafe(18)
    env = {**os.environ, TOKEN_ENV: token, RENDERER_TOKEN_ENV: secrets.token_urlsafe(18)}
    sock = loopback_socket() if tls else None  # bound here and handed over: no one can take the port between
    local = f"127.0.0.1:{sock.getsockname()[1]}" if sock else f"{host}:{port}"
    secure = ["--cert", tls[0], "--key", tls[1], "--local-fd", str(sock.fileno())] if sock else []
    enc = subprocess.Popen(_encoder("--host", host, "--port", str(port), "--eye-width", str(eye_width),
                                    "--fps", str(fps), "--mode", mode, *(["--start", start] if start else []),
                                    "--renderers-expected", str(renderers), *secure,
                                    *session_flags), env=env,
                           pass_fds=(sock.fileno(),) if sock else ())
    if sock:
        sock.close()  # the encoder holds it now
    procs = [enc]
    stopping = []

    def stop(*_):
        stopping.append(True)

    old = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        status = f"http://{local}/healthz"
        wait_for(status, lambda s: True, 30, procs)
        for _ in range(renderers):
            src = ["--synthetic", str(synthetic_ms)] if synthetic_ms is not None else [str(scene)]
            procs.append(subprocess.Popen(_renderer(*src, "--encoder", f"ws://{local}/renderers",
                                                    "--device", device, "--port", "0"), env=env))
        wait_for(status, lambda s: s["renderers"] >= renderers, ready_timeout, procs)
        url = f"{'https' if tls else 'http'}://{url_host or host}:{port}/?token={token}"
        print(f"session ready with {renderers} renderer(s): {url}", flush=True)
        if on_ready:
            on_ready(url, token)
        t0 = looked = time.monotonic()
        watch = Watch(f"http://{local}", token, renderers)
        while not stopping and all(pr.poll() is None for pr in procs):
            if stop_after is not None and time.monotonic() - t0 > stop_after:
                break
            if time.monotonic() - looked >= 1.0:
                looked = time.monotonic()
                watch.look()
            time.sleep(0.2)
        watch.look()  # a viewer who came and went since the last look (within a second) is still told
        dead = [pr for pr in procs if pr.poll() is not None]
        for pr in dead:
            print(f"up: {pr.args[2]} exited with status {pr.returncode}", file=sys.stderr)
        return 1 if dead and not stopping else 0
    finally:
        stop_all(procs)
        for s, h in old.items():
            signal.signal(s, h)
