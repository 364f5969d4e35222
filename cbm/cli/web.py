"""Publishing on the web: ``cbm export --format web`` (its writer, called from :mod:`.rtifiles`)
and ``cbm serve``."""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from cbm.cli.command import Command, UsageError, arg


def export_web(source: Path, out: Path) -> int:
    """``cbm export MODEL --format web -o SITE``: every model the file holds, in one web folder."""
    from cbm.fitting.core.atomic import output_bytes
    from cbm.fitting.formats.loader import load_any_model
    from cbm.web.site import write_site

    model = load_any_model(source)
    doc = write_site(out, model)
    h, w = model.shape
    names = ", ".join(m["label"] for m in doc["models"])
    print(
        f"wrote {out}/ (web folder: {names}; {w}x{h}, {doc['levels']} Deep Zoom levels, "
        f"{output_bytes(out) / 1e6:.1f} MB); open it with: cbm serve {out}"
    )
    return 0


def site_for(source: Path, tmp: Path) -> Path:
    """The web folder ``cbm serve`` serves for ``source``: the folder itself when it is one (it holds
    manifest.json), else ``source`` read as a model (a model file, an RTI file, a relight folder)
    and exported into ``tmp``."""
    from cbm.fitting.formats.loader import load_any_model
    from cbm.web.site import MANIFEST, write_site

    if source.is_dir() and (source / MANIFEST).is_file():
        return source
    folder = tmp / "site"
    write_site(folder, load_any_model(source))
    return folder


def run_serve(a: argparse.Namespace) -> int:
    from cbm.web.serve import server, url_of

    with tempfile.TemporaryDirectory(prefix="cbm-serve-") as tmp:
        folder = site_for(a.source, Path(tmp))
        try:
            httpd = server(folder, a.host, a.port)
        except OSError as exc:
            raise UsageError(
                f"cannot listen on {a.host}:{a.port}: {exc.strerror or exc}; give another --port"
            ) from None
        with httpd:
            print(f"serving {a.source} at {url_of(httpd)}  (Ctrl+C stops)", flush=True)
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
        "its address; given a model instead (a model file, a .ptm or .rti, a relight folder), export it to a "
        "temporary folder first.  It listens on "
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
