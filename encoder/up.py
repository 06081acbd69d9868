"""`instantxr up`: the whole session on one machine, without Kubernetes (the embedded default).

Starts the encoder and N renderer daemons as local processes (the same commands the
Kubernetes pods run), waits until the renderers have joined, prints the session URL, and
stops everything cleanly on Ctrl-C or SIGTERM.
"""

from __future__ import annotations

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


def up(scene: Path | None, renderers: int, host: str = "127.0.0.1", port: int = 8080, eye_width: int = 640,
       fps: float = 30.0, mode: str = "frames", synthetic_ms: float | None = None,
       device: str = "cpu", ready_timeout: float = 120.0, on_ready=None, stop_after: float | None = None,
       start: str | None = None) -> int:
    """Run until interrupted (or for stop_after seconds); returns the exit status: 1 when a process died.
    The session token is $INSTANTXR_TOKEN or a new random one; both tokens reach the children through
    their environment (argv is visible to every user of the machine)."""
    token = os.environ.get(TOKEN_ENV) or secrets.token_urlsafe(18)
    env = {**os.environ, TOKEN_ENV: token, RENDERER_TOKEN_ENV: secrets.token_urlsafe(18)}
    enc = subprocess.Popen(_encoder("--host", host, "--port", str(port), "--eye-width", str(eye_width),
                                    "--fps", str(fps), "--mode", mode, *(["--start", start] if start else [])),
                           env=env)
    procs = [enc]
    stopping = []

    def stop(*_):
        stopping.append(True)

    old = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        status = f"http://{host}:{port}/healthz"
        wait_for(status, lambda s: True, 30, procs)
        for _ in range(renderers):
            src = ["--synthetic", str(synthetic_ms)] if synthetic_ms is not None else [str(scene)]
            procs.append(subprocess.Popen(_renderer(*src, "--encoder", f"ws://{host}:{port}/renderers",
                                                    "--device", device, "--port", "0"), env=env))
        wait_for(status, lambda s: s["renderers"] >= renderers, ready_timeout, procs)
        url = f"http://{host}:{port}/?token={token}"
        print(f"session ready with {renderers} renderer(s): {url}", flush=True)
        if on_ready:
            on_ready(url, token)
        t0 = time.monotonic()
        while not stopping and all(pr.poll() is None for pr in procs):
            if stop_after is not None and time.monotonic() - t0 > stop_after:
                break
            time.sleep(0.2)
        dead = [pr for pr in procs if pr.poll() is not None]
        for pr in dead:
            print(f"up: {pr.args[2]} exited with status {pr.returncode}", file=sys.stderr)
        return 1 if dead and not stopping else 0
    finally:
        stop_all(procs)
        for s, h in old.items():
            signal.signal(s, h)
