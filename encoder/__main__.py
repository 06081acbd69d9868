"""`instantxr-encoder` (also `instantxr encoder`, `python -m instantxr.encoder`): the session server.

The encoder's own program: it imports nothing of the renderer, so its image ships without it. Tokens come
from files or the environment (INSTANTXR_TOKEN, INSTANTXR_RENDERER_TOKEN), never the command line, and
nothing it prints carries one.
"""

from __future__ import annotations

import argparse
import asyncio
import signal
import socket
import ssl
import sys

from . import protocol as p
from .resolution import LEVELS


def positive(kind, upper: float):
    def parse(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not 0 < v <= upper:
            raise argparse.ArgumentTypeError(f"{text} is outside (0, {upper:g}]")
        return v
    return parse


class Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, as every other failure is
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    s = Parser(prog="instantxr-encoder",
                                description="session server: clients, scheduling, reordering, H.264 streaming")
    s.add_argument("--host", default="127.0.0.1")
    s.add_argument("--port", type=positive(int, 65535), default=8080)
    s.add_argument("--token-file", help=f"file holding the session token (default: ${p.TOKEN_ENV})")
    s.add_argument("--renderer-token-file",
                   help=f"file holding the token renderers must present (default: ${p.RENDERER_TOKEN_ENV})")
    s.add_argument("--eye-width", type=positive(int, 4096), default=640, help="pixels per eye (at most 4096)")
    s.add_argument("--fps", type=positive(float, 240), default=30.0)
    s.add_argument("--mode", default="frames", choices=["frames", "tiles"])
    s.add_argument("--deadline-frames", type=positive(float, 600), default=6.0)
    s.add_argument("--preset", default="ultrafast")
    s.add_argument("--crf", type=int, choices=range(0, 52), metavar="0..51", default=23)
    s.add_argument("--mono", action="store_true", help="one eye only")
    s.add_argument("--overlay", action="store_true", help="debug overlay: index, pose and render ms in each frame")
    s.add_argument("--cert", help="TLS certificate (WebXR needs a secure context beyond localhost)")
    s.add_argument("--key", help="TLS private key")
    s.add_argument("--local-fd", type=positive(int, 1 << 20),
                   help="also serve plain HTTP on this inherited socket, bound to a loopback port (`up --lan`: "
                   "renderers on this machine, beside TLS)")
    s.add_argument("--start", metavar="X,Y,Z,YAW,PITCH", help="where a desktop viewer starts (XR metres, radians)")
    s.add_argument("--renderers-expected", type=int, choices=range(0, 1025), metavar="0..1024", default=0,
                   help="how many renderers the session is meant to have: the page says 'N of M joined'")
    s.add_argument("--renderers-expected-file", metavar="PATH",
                   help="a file holding that count, re-read every 2 s (a mounted ConfigMap: scaling needs no restart)")
    s.add_argument("--no-depth", action="store_true",
                   help="frames without depth (clients reproject by rotation only; the stream is ~10%% smaller)")
    s.add_argument("--no-reuse", action="store_true",
                   help="renderers render every frame afresh (by default they reuse what their last frame shows)")
    s.add_argument("--foveation", default="off", choices=list(LEVELS),
                   help="fixed foveated rendering: a full-resolution inset about each lens centre, a coarser surround")
    s.add_argument("--dynamic-resolution", action="store_true",
                   help="hold --fps by coarsening the surround (the whole image with --foveation off) when renderers "
                   "fall behind, and refining it when they have time to spare")
    return s


def config(a):
    from .server import SessionConfig

    try:
        start = p.parse_start(a.start) if a.start else None
    except p.ProtocolError as e:
        raise SystemExit(f"encoder: --start: {e}") from None
    try:
        token = p.read_token(a.token_file, p.TOKEN_ENV)
        rtoken = p.read_token(a.renderer_token_file, p.RENDERER_TOKEN_ENV)
    except ValueError as e:
        raise SystemExit(f"encoder: {e}") from None
    return SessionConfig(token, rtoken, a.eye_width, a.fps, a.mode, a.deadline_frames, a.preset, a.crf,
                         not a.mono, a.overlay, start, renderers_expected=a.renderers_expected,
                         renderers_expected_file=a.renderers_expected_file,
                         depth=not a.no_depth, reuse=not a.no_reuse, foveation=a.foveation,
                         dynamic_resolution=a.dynamic_resolution)


async def run(a, cfg, stop: asyncio.Event) -> None:
    from .server import serve, session_url

    try:
        local = socket.socket(fileno=a.local_fd) if a.local_fd else None
        runner = await serve(cfg, a.host, a.port, stop, a.cert, a.key, local)
    except (OSError, ssl.SSLError) as e:  # a port in use, a bad address, an unreadable certificate
        raise SystemExit(f"encoder: cannot serve on {a.host}:{a.port}: {e.strerror or e}") from None
    print(f"encoder: serving {session_url(a.host, a.port, bool(a.cert))} (the page needs ?token=)",
          file=sys.stderr, flush=True)
    await stop.wait()
    await runner.cleanup()


def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    cfg = config(a)

    async def runner():
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        await run(a, cfg, stop)

    asyncio.run(runner())
    return 0


if __name__ == "__main__":
    sys.exit(main())
