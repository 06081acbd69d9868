"""A headset stand-in for the end-to-end test, run inside the test cluster's network namespace: it opens the
session page, joins the session's WebSocket with its token, sends poses at 100 Hz like the web client and
keeps the H.264 packets it gets back, decoded.

    python session_client.py SPEC.json OUT_DIR

SPEC: {"url": page URL with ?token=, "eye": [w, h], "projection": col-major 4x4, "c2w": col-major 4x4 (XR
metres), "frames": how many decoded frames to wait for, "timeout": seconds}. OUT_DIR gets frame.npy (the last
decoded frame, side by side) and result.json (packet and frame counts, first-frame latency, the page's size).
"""

from __future__ import annotations

import asyncio
import json
import sys
import time
import urllib.parse
from pathlib import Path

import numpy as np
from aiohttp import ClientSession, WSMsgType

from instantxr.encoder import protocol as p
from instantxr.encoder.video import H264Decoder


async def run(spec: dict) -> tuple[dict, np.ndarray | None]:
    url = urllib.parse.urlsplit(spec["url"])
    token = urllib.parse.parse_qs(url.query)["token"][0]
    w, h = spec["eye"]
    eyes = [{"viewport": [0, 0, w, h], "projection": spec["projection"]}] * 2
    dec, last, res = H264Decoder(), None, {"packets": 0, "key_frames": 0, "decoded": 0}
    t0 = time.monotonic()
    async with ClientSession() as http:
        async with http.get(spec["url"]) as page:
            body = await page.text()
            res["page_status"], res["page_bytes"] = page.status, len(body)
        ws_url = urllib.parse.urlunsplit(("ws", url.netloc, "/session", "", ""))
        async with http.ws_connect(ws_url) as ws:
            await ws.send_str(json.dumps({"type": "hello", "version": 1, "token": token, "eyes": eyes}))
            seq = 0
            while res["decoded"] < spec["frames"] and time.monotonic() - t0 < spec["timeout"]:
                await ws.send_str(json.dumps({"type": "pose", "seq": seq, "t": seq * 10.0,
                                              "eyes": [spec["c2w"], spec["c2w"]]}))
                seq += 1
                try:
                    msg = await ws.receive(timeout=0.01)
                except TimeoutError:
                    continue
                if msg.type == WSMsgType.TEXT:
                    m = json.loads(msg.data)
                    if m.get("type") == "config":
                        res["config"] = {k: m.get(k) for k in ("codec", "width", "height", "layout")}
                    elif m.get("type") == "error":
                        raise SystemExit(f"session_client: the encoder refused: {m}")
                elif msg.type == WSMsgType.BINARY:
                    pk = p.decode_video(msg.data)
                    res["packets"] += 1
                    res["key_frames"] += pk.key
                    for frame in dec.decode(pk.payload):
                        res["decoded"] += 1
                        last = frame
                        res.setdefault("first_frame_s", round(time.monotonic() - t0, 3))
                elif msg.type in (WSMsgType.CLOSE, WSMsgType.CLOSED, WSMsgType.ERROR):
                    raise SystemExit(f"session_client: the encoder closed the session ({ws.close_code})")
    res["poses_sent"] = seq
    res["seconds"] = round(time.monotonic() - t0, 3)
    return res, last


def main() -> None:
    spec = json.loads(Path(sys.argv[1]).read_text())
    out = Path(sys.argv[2])
    out.mkdir(parents=True, exist_ok=True)
    res, frame = asyncio.run(run(spec))
    if frame is not None:
        np.save(out / "frame.npy", frame)
    (out / "result.json").write_text(json.dumps(res, indent=1))
    print(json.dumps(res))


if __name__ == "__main__":
    main()
