"""``cbm serve``: a web folder (or a model, exported to a temporary one) on a local HTTP server.

The standard library's server, threaded, with what a tiled viewer needs of it: byte ranges
(``Range: bytes=a-b``, answered 206 with ``Content-Range``; OpenLIME reads a tarzoom's tiles so),
the types of the files a web folder holds, and no caching of the manifest while a folder is being
re-exported.  It listens on 127.0.0.1 unless told otherwise: a model is nobody else's to see.
"""

from __future__ import annotations

import os
import re
from functools import partial
from http import HTTPStatus
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

_RANGE = re.compile(r"^bytes=(\d*)-(\d*)$")

TYPES = {
    ".js": "text/javascript",
    ".mjs": "text/javascript",
    ".json": "application/json",
    ".dzi": "application/xml",
    ".tzi": "application/json",
    ".tzb": "application/octet-stream",
    ".png": "image/png",
    ".jpg": "image/jpeg",
    ".webp": "image/webp",
}


class Handler(SimpleHTTPRequestHandler):
    """Files of one folder, with single byte ranges and quiet logs."""

    extensions_map = {**SimpleHTTPRequestHandler.extensions_map, **TYPES}

    def log_message(self, format: str, *args) -> None:  # noqa: A002 - the base class's name
        pass

    def end_headers(self) -> None:
        self.send_header("Accept-Ranges", "bytes")
        self.send_header("Cache-Control", "no-cache")
        super().end_headers()

    def send_head(self):
        spec = self.headers.get("Range")
        if spec is None:
            return super().send_head()
        path = Path(self.translate_path(self.path))
        m = _RANGE.match(spec.strip())
        if not path.is_file() or m is None or m.groups() == ("", ""):
            return super().send_head()
        size = path.stat().st_size
        first, last = m.groups()
        if first == "":  # the last N bytes
            start, end = max(0, size - int(last)), size - 1
        else:
            start, end = int(first), min(int(last), size - 1) if last else size - 1
        if start >= size or start > end:
            self.send_response(HTTPStatus.REQUESTED_RANGE_NOT_SATISFIABLE)
            self.send_header("Content-Range", f"bytes */{size}")
            self.send_header("Content-Length", "0")
            self.end_headers()
            return None
        f = path.open("rb")
        f.seek(start)
        self.send_response(HTTPStatus.PARTIAL_CONTENT)
        self.send_header("Content-Type", self.guess_type(str(path)))
        self.send_header("Content-Range", f"bytes {start}-{end}/{size}")
        self.send_header("Content-Length", str(end - start + 1))
        self.end_headers()
        self._left = end - start + 1
        return f

    def copyfile(self, source, outputfile) -> None:
        left = getattr(self, "_left", None)
        if left is None:
            return super().copyfile(source, outputfile)
        while left > 0:
            chunk = source.read(min(left, 1 << 16))
            if not chunk:
                break
            outputfile.write(chunk)
            left -= len(chunk)
        self._left = None


def server(folder: str | os.PathLike, host: str = "127.0.0.1", port: int = 0) -> ThreadingHTTPServer:
    """A server of ``folder`` bound to ``host``:``port`` (0: a free port), not yet serving."""
    httpd = ThreadingHTTPServer((host, port), partial(Handler, directory=str(folder)))
    httpd.daemon_threads = True
    return httpd


def url_of(httpd: ThreadingHTTPServer) -> str:
    host, port = httpd.server_address[:2]
    shown = f"[{host}]" if ":" in host else host
    return f"http://{shown}:{port}/"
