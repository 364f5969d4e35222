"""Publishing on the web: ``cbm export --format web`` (its writer, called from :mod:`.rtifiles`)
and ``cbm serve``."""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from cbm.cli.command import Command, UsageError, arg


def export_web(source: Path, out: Path) -> int:
    """``cbm export MODEL --format web -o SITE``: every model the file holds, in one web folder."""
    from cbm.fitting.formats.loader import load_any_model
    from cbm.web.site import folder_bytes, write_site

    model = load_any_model(source)
    doc = write_site(out, model)
    h, w = model.shape
    names = ", ".join(m["label"] for m in doc["models"])
    print(
        f"wrote {out}/ (web folder: {names}; {w}x{h}, {doc['levels']} Deep Zoom levels, "
        f"{folder_bytes(out) / 1e6:.1f} MB); open it with: cbm serve {out}"
    )
    return 0


def run_serve(a: argparse.Namespace) -> int:
    from cbm.fitting.formats.loader import load_any_model
    from cbm.web.serve import server, url_of
    from cbm.web.site import MANIFEST, write_site

    source: Path = a.source
    with tempfile.TemporaryDirectory(prefix="cbm-serve-") as tmp:
        if source.is_dir():
            if not (source / MANIFEST).is_file() and not (source / "info.json").is_file():
                raise UsageError(
                    f"{source}: holds no {MANIFEST} (a cbm web folder) or info.json (a relight folder); "
                    "give a model file or a folder cbm export --format web wrote"
                )
            folder = source
        else:
            folder = Path(tmp) / "site"
            write_site(folder, load_any_model(source))
        try:
            httpd = server(folder, a.host, a.port)
        except OSError as exc:
            raise UsageError(
                f"cannot listen on {a.host}:{a.port}: {exc.strerror or exc}; give another --port"
            ) from None
        with httpd:
            print(f"serving {source} at {url_of(httpd)}  (Ctrl+C stops)", flush=True)
            try:
                httpd.serve_forever()
            except KeyboardInterrupt:
                print("stopped")
    return 0


COMMANDS = (
    Command(
        "serve",
        "serve a model or a web folder on this computer, for a browser",
        "Serve a web folder (cbm export MODEL --format web -o FOLDER) on a local web server and print "
        "its address; given a model file instead, export it to a temporary folder first.  It listens on "
        "127.0.0.1, this computer alone, unless --host says otherwise (0.0.0.0: every interface, the "
        "network can see the model).  Byte ranges are served, for tiled folders that read them.",
        ("cbm serve icon.exr", "cbm serve site/ --port 8080", "cbm serve site/ --host 0.0.0.0 --port 8080"),
        (
            arg("source", type=Path, help="a model file (.exr, .ptm, .rti, a relight folder) or a web folder"),
            arg("--port", type=int, default=8000, help="port to listen on (default 8000; 0: any free port)"),
            arg("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1, this computer only)"),
        ),
        run_serve,
    ),
)
