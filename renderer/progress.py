"""A running command's progress over HTTP: GET /progress answers one small JSON object.

A train pod serves it for the operator to read into the Scene's status (step, PSNR, time left): the operator
pulls at its own pace, so the pod needs no API credentials. Read-only, no request body is read; each
connection has its own daemon thread, so a slow client holds only itself, and closing never waits for one
(training's end and its save do not depend on who is connected).
"""

import json
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer


class _Handler(BaseHTTPRequestHandler):
    timeout = 5  # seconds a client may take to send its request line

    def do_GET(self):  # noqa: N802 (the http.server API)
        if self.path != "/progress":
            self.send_error(404)
            return
        body = json.dumps(self.server.snapshot(), allow_nan=False).encode()
        self.send_response(200)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def log_message(self, *args):  # the operator asks every 10 s: no log line each time
        pass


class _Server(ThreadingHTTPServer):
    daemon_threads = True
    block_on_close = False


class ProgressServer:
    """Serves snapshot() at http://HOST:PORT/progress from a daemon thread until closed."""

    def __init__(self, snapshot, port: int, host: str = "0.0.0.0"):
        self.httpd = _Server((host, port), _Handler)
        self.httpd.snapshot = snapshot
        self.port = self.httpd.server_address[1]
        self.thread = threading.Thread(target=self.httpd.serve_forever, name="progress", daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
