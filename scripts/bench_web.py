"""The web folder measured: what its storage costs at held-out lights, its size against relight's
folders, how fast a big model opens in the page, and a frame of each model on the page.

usage: python scripts/bench_web.py [--side 6000] [--skip-big]

1. Held-out: the bundled icon split as ``cbm demo`` splits it, every basis fitted on the rest
   (``--models ptm,hsh,rbf,cbm``), exported to a web folder; the models the folder's own full-size
   tiles hold (numpy, as the page's twin) against the model file's, mean per-photo PSNR at the
   held-out lights.  Sizes: the folder, the model file, and relight folders of the PTM, HSH and
   RBF (deepzoom and plain layouts).
2. Big: a SIDE x SIDE PTM (the icon's, enlarged) exported, opened in a 1280x800 page (chromium,
   SwiftShader) 3 times, each in a browser just started: seconds from navigation to
   ``data-state="ready"``, tiles fetched (positions and files), then at 1:1 the full level's tiles
   fetched and those the view meets; the full-resolution save of a 4096x4096 one against the numpy
   render at 5 lights.
3. Saves: each model's saved image on the icon's page against ``cbm relight`` at 5 lights.
4. Frames: each model's frame on the icon's page (``cbm.bench``), interleaved runs, as ratios to PTM's.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

CHROMIUM = "/usr/bin/chromium"
RUNS = 5
LIGHTS = ("0.3,0.3,0.9", "-0.6,0.2,0.77", "0.1,-0.8,0.59", "0,0,1", "0.9,0.1,0.42")


def folder_mb(path: Path) -> float:
    from cbm.fitting.core.atomic import output_bytes

    return output_bytes(path) / 1e6


def heldout(tmp: Path) -> None:
    from cbm.assets import asset
    from cbm.fitting.capture.load import load_capture
    from cbm.fitting.evaluation.heldout import capture_lights, heldout_split
    from cbm.fitting.evaluation.metrics import error_stats
    from cbm.fitting.formats.loader import load_any_model
    from cbm.fitting.models.reference import render
    from cbm.web.site import stored_model

    source = Path(str(asset("samples/icon/dirs.lp")))
    train, held = heldout_split(source, tmp)
    model_file = tmp / "icon.exr"
    subprocess.run(
        ["cbm", "fit", str(train), "--models", "ptm,hsh,rbf,cbm", "-o", str(model_file)],
        check=True,
        capture_output=True,
    )
    t = time.perf_counter()
    subprocess.run(["cbm", "export", str(model_file), "--format", "web", "-o", str(tmp / "site")], check=True)
    export_s = time.perf_counter() - t
    model = load_any_model(model_file)
    stored = stored_model(tmp / "site", model)
    photos = load_capture(held, progress=False)
    tile = photos.tile(0, photos.shape[0])
    lights = capture_lights(photos)
    print(f"icon {model.shape[1]}x{model.shape[0]}, {len(lights)} held-out lights; export {export_s:.1f} s")
    for which in model.models:

        def mpsnr(m, which=which):
            return np.mean(
                [
                    error_stats(render(m, which, [l]), p, m.color_space, v).psnr
                    for l, p, v in zip(lights, tile.full, tile.valid)
                ]
            )

        a, b = mpsnr(model), mpsnr(stored)
        print(f"  {which}: model file {a:.3f} dB, web folder {b:.3f} dB ({b - a:+.3f} dB)")
    relight = {"image": 0.0, "deepzoom": 0.0}
    for basis in ("ptm", "hsh", "rbf"):
        for layout in relight:
            out = tmp / f"relight_{basis}_{layout}"
            subprocess.run(
                ["cbm", "export", str(model_file), "--format", "relight", "--model", basis]
                + ["--layout", layout, "-o", str(out)],
                check=True,
                capture_output=True,
            )
            relight[layout] += folder_mb(out)
    doc = json.loads((tmp / "site" / "manifest.json").read_text())
    by_model = {
        m["name"]: sum(folder_mb(tmp / "site" / "planes" / f"{i['name']}_files") for i in m["images"])
        for m in doc["models"]
    }
    ours = by_model["ptm"] + by_model["hsh"] + by_model["rbf"]
    print(
        f"  sizes: web folder {folder_mb(tmp / 'site'):.2f} MB (planes: "
        + ", ".join(f"{k} {v:.2f}" for k, v in by_model.items())
        + f"; manifest {(tmp / 'site' / 'manifest.json').stat().st_size / 1e6:.2f}); model file "
        f"{model_file.stat().st_size / 1e6:.2f} MB; relight PTM + HSH + RBF folders: deepzoom layout "
        f"{relight['deepzoom']:.2f} MB, plain {relight['image']:.2f} MB; web PTM + HSH + RBF planes "
        f"{ours:.2f} MB: {ours / relight['deepzoom']:.2f}x relight's deepzoom, {ours / relight['image']:.2f}x its plain"
    )
    return tmp / "site", model_file


def serve(folder: Path) -> str:
    from cbm.web.serve import server, url_of

    httpd = server(folder)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    return url_of(httpd)


def enlarged(model_file: Path, side: int):
    import cv2

    from cbm.fitting.formats.loader import load_any_model
    from cbm.fitting.models.model import Model

    small = load_any_model(model_file)
    channels = {
        c: cv2.resize(small.channel(c), (side, side), interpolation=cv2.INTER_LINEAR)
        for c in small.channels
        if c.startswith("ptm.")
    }
    return Model(channels, {k: v for k, v in small.meta.items() if k not in ("hsh", "rbf", "cbm")})


# when data-state first reads "ready", by the page's clock (milliseconds from the navigation's start)
READY_CLOCK = """new MutationObserver(() => {
  const root = document.getElementById('cbm');
  if (root && root.dataset.state === 'ready' && window.readyAt === undefined) window.readyAt = performance.now();
}).observe(document, { attributes: true, subtree: true });"""


def launch(pw):
    return pw.chromium.launch(executable_path=CHROMIUM, args=["--use-angle=swiftshader", "--enable-unsafe-swiftshader"])


def big(pw, tmp: Path, model_file: Path, side: int) -> None:
    from cbm.web.site import write_site

    t = time.perf_counter()
    write_site(tmp / f"big{side}", enlarged(model_file, side), progress=False)
    print(f"{side}x{side} PTM: export {time.perf_counter() - t:.1f} s, {folder_mb(tmp / f'big{side}'):.1f} MB")
    url = serve(tmp / f"big{side}")
    for run in range(3):  # each in a browser of its own, just started
        browser = launch(pw)
        pg = browser.new_page(viewport={"width": 1280, "height": 800})
        pg.add_init_script(READY_CLOCK)
        t = time.perf_counter()
        pg.goto(url + "index.html")
        pg.wait_for_selector("#cbm[data-state=ready]", timeout=60_000)
        ready_s = time.perf_counter() - t
        in_page = pg.evaluate("window.readyAt") / 1000
        fetched = pg.evaluate("cbm.cache.fetched")
        positions = {u.split("_files/")[1].rsplit(".", 1)[0] for u in fetched}
        print(
            f"  run {run + 1}: ready {ready_s:.2f} s after the call to navigate ({in_page:.2f} s after the "
            f"navigation's start by the page's clock), {len(positions)} tiles ({len(fetched)} files)"
        )
        if run == 2:
            before = len(fetched)
            pg.evaluate(f"location.hash = '#model=ptm&zoom=1&x={side / 2}&y={side / 2}&light=0,0,1'")
            pg.wait_for_selector("#cbm[data-state=ready]", timeout=60_000)
            new = pg.evaluate("cbm.cache.fetched")[before:]
            top = pg.evaluate("cbm.manifest.levels") - 1
            full = {u.rsplit("/", 1)[1].split(".")[0] for u in new if f"_files/{top}/" in u}
            rect = pg.evaluate("cbm.viewRect(cbm.gl.canvas.width, cbm.gl.canvas.height).rect")
            meets = {
                f"{c}_{r}"
                for c in range(int(rect[0] // 256), int(np.ceil(rect[2] / 256)))
                for r in range(int(rect[1] // 256), int(np.ceil(rect[3] / 256)))
            }
            print(f"  zoom 1:1 at the centre: {len(full)} full-level tiles fetched, the view meets {len(meets)}")
        browser.close()


def save_big(browser, tmp: Path, model_file: Path) -> None:
    from cbm.fitting.core.lights import parse_light
    from cbm.fitting.models.reference import exposure_to_uint8, render
    from cbm.web.site import write_site

    model = enlarged(model_file, 4096)
    write_site(tmp / "big4096", model, progress=False)
    url = serve(tmp / "big4096")
    pg = browser.new_context(viewport={"width": 1280, "height": 800}, accept_downloads=True).new_page()
    pg.goto(url + "index.html")
    pg.wait_for_selector("#cbm[data-state=ready]", timeout=60_000)
    for light in LIGHTS:
        pg.evaluate(f"location.hash = '#model=ptm&light={light}'")
        pg.wait_for_selector("#cbm[data-state=ready]", timeout=60_000)
        t = time.perf_counter()
        got = saved(pg)
        s = time.perf_counter() - t
        want = exposure_to_uint8(render(model, "ptm", [parse_light(light)]), 1.0, model.color_space)
        d = got - want
        print(f"  4096x4096 save at {light}: {s:.1f} s, RMSE {np.sqrt(np.mean(d * d)):.2f}, max {np.abs(d).max():.0f}")


def saved(pg) -> np.ndarray:
    from PIL import Image

    with pg.expect_download(timeout=600_000) as info:
        pg.click("#save")
    return np.asarray(Image.open(info.value.path()).convert("RGB")).astype(np.float64)


def saves(browser, site: Path, model_file: Path) -> None:
    from cbm.fitting.core.lights import parse_light
    from cbm.fitting.formats.loader import load_any_model
    from cbm.fitting.models.reference import exposure_to_uint8, render

    model = load_any_model(model_file)
    url = serve(site)
    pg = browser.new_context(viewport={"width": 1280, "height": 800}, accept_downloads=True).new_page()
    pg.goto(url + "index.html")
    pg.wait_for_selector("#cbm[data-state=ready]", timeout=60_000)
    print("the icon's saved images against cbm relight at 5 lights, RMSE (largest) in levels:")
    for which in model.models:
        row = []
        for light in LIGHTS:
            pg.evaluate(f"location.hash = '#model={which}&light={light}'")
            pg.wait_for_selector("#cbm[data-state=ready]", timeout=60_000)
            d = saved(pg) - exposure_to_uint8(render(model, which, [parse_light(light)]), 1.0, model.color_space)
            row.append(f"{np.sqrt(np.mean(d * d)):.2f} ({np.abs(d).max():.0f})")
        print(f"  {which}: " + ", ".join(row))
    pg.close()


def frames(browser, site: Path) -> None:
    url = serve(site)
    pg = browser.new_page(viewport={"width": 1280, "height": 800})
    pg.goto(url + "index.html")
    pg.wait_for_selector("#cbm[data-state=ready]", timeout=60_000)
    models = pg.evaluate("cbm.manifest.models.map((m) => m.name)")
    times: dict[str, list[float]] = {m: [] for m in models}
    for _ in range(RUNS):
        for m in models:
            pg.evaluate(f"location.hash = '#model={m}&light=0.3,0.3,0.9'")
            pg.wait_for_selector("#cbm[data-state=ready]", timeout=60_000)
            times[m].append(pg.evaluate("cbm.bench(5)"))
    size = pg.evaluate("[cbm.gl.canvas.width, cbm.gl.canvas.height]")
    ptm = np.median(times["ptm"])
    print(f"frames on the icon's page ({size[0]}x{size[1]} canvas, SwiftShader), median of {RUNS} interleaved runs:")
    for m in models:
        print(f"  {m}: {np.median(times[m]):.1f} ms, {np.median(times[m]) / ptm:.2f}x PTM")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--side", type=int, default=6000)
    p.add_argument("--skip-big", action="store_true")
    a = p.parse_args(argv)
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory() as tmp, sync_playwright() as pw:
        tmp = Path(tmp)
        site, model_file = heldout(tmp)
        browser = launch(pw)
        saves(browser, site, model_file)
        frames(browser, site)
        if not a.skip_big:
            big(pw, tmp, model_file, a.side)
            save_big(browser, tmp, model_file)
        browser.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
