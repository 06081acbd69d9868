"""A pooled renderer (a Scene's warm renderers): loaded, joined to nobody, until the operator assigns it to a
session with POST /assign. Bad assignments are refused plainly and change nothing; a good one joins the
session's encoder, whose viewer then gets frames; it is assigned once."""

import asyncio
import json
import socket

from aiohttp import ClientSession
from test_stream import RTOKEN, Stack, port, watch  # noqa: F401 (port is a fixture)

from instantxr.renderer.daemon import Daemon, PatternBackend, serve

POOL = "pool-token-123"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_pooled_renderer_waits_then_joins_the_session_it_is_assigned_to(port, tmp_path):  # noqa: F811
    ctl = free_port()

    async def run():
        async with Stack(port, renderers=0), ClientSession() as http:
            keep = tmp_path / "assignment.json"
            daemon, stop = Daemon(PatternBackend(10.0), "", pool_token=POOL, keep=keep), asyncio.Event()
            task = asyncio.create_task(serve(daemon, "127.0.0.1", ctl, stop))
            url = f"http://127.0.0.1:{ctl}/assign"
            good = json.dumps({"encoder": f"ws://127.0.0.1:{port}/renderers", "token": RTOKEN})
            auth = {"Authorization": f"Bearer {POOL}"}

            async def post(body, headers=auth):
                async with http.post(url, data=body, headers=headers) as r:
                    return r.status, await r.text()

            for _ in range(200):  # loaded (PatternBackend: at once) and serving
                try:
                    async with http.get(f"http://127.0.0.1:{ctl}/healthz") as r:
                        if r.status == 200:
                            break
                except OSError:
                    pass
                await asyncio.sleep(0.02)
            refused = [
                await post(good, {}),  # no pool token
                await post(good, {"Authorization": "Bearer wrong"}),
                await post("not json"),
                await post(json.dumps({"encoder": "http://evil/", "token": "t"})),
                await post(json.dumps({"encoder": f"ws://127.0.0.1:{port}/renderers", "token": ""})),
                await post(json.dumps({"encoder": "ws://a/b", "token": "t", "more": 1})),
                await post("x" * 10_000),
            ]
            async with http.get(f"http://127.0.0.1:{port}/healthz") as r:
                before = (await r.json())["renderers"]
            # two at once, one of them sent in pieces: exactly one session gets it
            other = json.dumps({"encoder": "ws://127.0.0.1:1/renderers", "token": "another"})
            first, second = await asyncio.gather(post(good), post(slowly(other)))
            again = await post(good)  # the same assignment again (an answer lost): done
            packets, _ = await watch(http, port, 60.0, frames=5)
            stop.set()
            await task
            return refused, before, (first, second), again, len(packets), keep

    refused, before, (first, second), again, frames, keep = asyncio.run(run())
    codes = [c for c, _ in refused]
    assert codes == [401, 401, 400, 400, 400, 400, 413], refused
    assert "ws:// or wss://" in refused[3][1] and "1 to 256" in refused[4][1]
    assert before == 0, "a pooled renderer joined a session before it was assigned"
    assert first[0] == 200 and second[0] == 409 and again[0] == 200, (first, second, again)
    assert frames >= 5, "the assigned renderer did not render the session's frames"
    # a restarted container (its pod's emptyDir kept the assignment) rejoins without being told again
    assert oct(keep.stat().st_mode & 0o777) == "0o600"
    restarted = Daemon(PatternBackend(10.0), "", pool_token=POOL, keep=keep)
    restarted.resume()
    assert restarted.assigned.is_set() and restarted.encoder_url.endswith("/renderers")


async def slowly(body: str):
    """A body in pieces, a moment apart (a read of what has arrived so far would take half of it)."""
    half = len(body) // 2
    yield body[:half].encode()
    await asyncio.sleep(0.2)
    yield body[half:].encode()


def test_the_pool_flag_needs_its_token_and_no_encoder(tmp_path):
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if not k.startswith("INSTANTXR_")}
    cli = [sys.executable, "-m", "instantxr.renderer.cli", "renderer", "--synthetic", "5", "--port", "0"]
    r = subprocess.run([*cli, "--pool"], env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and "INSTANTXR_POOL_TOKEN" in r.stderr, r.stderr
    r = subprocess.run([*cli, "--pool", "--encoder", "ws://x/renderers"], env=env, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2 and "not allowed with argument" in r.stderr, r.stderr
