"""The web folder (cbm export --format web), its page in a real browser, and cbm serve.

The browser is Debian's chromium (installed by ``make``), driven by Playwright, headless, with
WebGL2 through SwiftShader.  A saved image is the page's Save image download: the render at the
model's full resolution, compared with what ``cbm relight`` writes (the numpy render).
"""

from __future__ import annotations

import io
import json
import shutil
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from cbm.cli import main
from cbm.fitting.core.atomic import output_bytes
from cbm.fitting.core.errors import CbmError
from cbm.fitting.core.lights import parse_light
from cbm.fitting.formats.loader import load_any_model
from cbm.fitting.models.model import Model
from cbm.fitting.models.reference import exposure_to_uint8, render, surface_normals
from cbm.web import planes
from cbm.web.site import stored_model, write_site

LIGHTS = ("0.3,0.3,0.9", "-0.6,0.2,0.77", "0.1,-0.8,0.59", "0,0,1", "0.9,0.1,0.42")

pytestmark = pytest.mark.slow


def relight(model: Model, which: str, lights) -> np.ndarray:
    """What cbm relight writes: the numpy render, exposure 1, as 8-bit display values."""
    return exposure_to_uint8(render(model, which, [parse_light(l) for l in lights]), 1.0, model.color_space)


def differences(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    d = a.astype(np.float64) - b.astype(np.float64)
    return float(np.sqrt(np.mean(d * d))), float(np.abs(d).max())


def fitted_icon(tmp_path_factory, capture: Path, models: str) -> Path:
    """The bundled icon at half size fitted with ``models`` (cbm fit's --models), its model file."""
    out = tmp_path_factory.mktemp("icon") / "icon.exr"
    assert main(["fit", str(capture), "--scale", "0.5", "--models", models, "-o", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def icon(tmp_path_factory, real_capture) -> Path:
    """The bundled icon at half size, fitted with every basis: PTM, HSH, RBF and the default CBM."""
    return fitted_icon(tmp_path_factory, real_capture, "ptm,hsh,rbf,cbm")


@pytest.fixture(scope="module")
def icon_site(icon, tmp_path_factory) -> Path:
    site = tmp_path_factory.mktemp("sites") / "icon"
    assert main(["export", str(icon), "--format", "web", "-o", str(site)]) == 0
    return site


def ready(pg, timeout: float = 60_000) -> None:
    pg.wait_for_selector("#cbm[data-state=ready]", timeout=timeout)


def open_view(pg, url: str, hash_: str = "") -> None:
    pg.goto(url + "index.html" + hash_)
    ready(pg)


def show(pg, hash_: str) -> None:
    pg.evaluate(f"location.hash = {json.dumps(hash_)}")
    ready(pg)


def saved(pg, timeout: float = 120_000) -> np.ndarray:
    """The image the Save image button downloads, (H, W, 3) uint8."""
    with pg.expect_download(timeout=timeout) as info:
        pg.click("#save")
    return np.asarray(Image.open(info.value.path()).convert("RGB"))


# --------------------------------------------------------------------------------------------------
# the folder


def test_a_web_folder_is_a_page_a_manifest_and_a_deep_zoom_pyramid_of_every_plane_image(icon_site):
    doc = json.loads((icon_site / "manifest.json").read_text())
    assert {m["name"] for m in doc["models"]} == {"ptm", "hsh", "rbf", "cbm"}
    assert '<script type="module" src="js/main.js">' in (icon_site / "index.html").read_text()
    for js in ("main.js", "gl.js", "tiles.js", "state.js", "ui.js"):
        assert (icon_site / "js" / js).is_file()
    w, h = doc["width"], doc["height"]
    sizes = planes.level_sizes(w, h)
    assert sizes[0] == (1, 1) and sizes[-1] == (w, h) and len(sizes) == doc["levels"]
    for m in doc["models"]:
        assert "#version 300 es" in m["fragment"] and "QUANTISED_TEXELS" in m["fragment"]
        for image in m["images"]:
            dzi = (icon_site / "planes" / f"{image['name']}.dzi").read_text()
            assert f'Width="{w}" Height="{h}"' in dzi and 'TileSize="256"' in dzi and 'Overlap="1"' in dzi
            for k, size in enumerate(sizes):
                for c, r in planes.tiles_of(size):
                    tile = icon_site / "planes" / f"{image['name']}_files" / str(k) / f"{c}_{r}.{image['format']}"
                    x0, y0, x1, y1 = planes.tile_box(size, c, r)
                    assert Image.open(tile).size == (x1 - x0, y1 - y0)
        # every texture a program samples has its slots and its scale and offset
        for texture, slots in m["slots"].items():
            assert len(slots) == 4 and texture in doc["planes"]


def test_stored_words_dequantise_to_the_coefficients_within_half_a_step(icon):
    model = load_any_model(icon)
    for which in model.models:
        for wide in (frozenset(), frozenset(planes.channels_of(model, which)[:2])):
            p = planes.quantise(model, which, wide)
            values = planes.dequantise(p.units(), p.scale, p.offset)
            assert np.array_equal(p.from_images([p.image(j) for j in range(p.count)]), p.words)
            for i, c in enumerate(p.channels):
                step = max(float(p.scale[i]) / p.top(i), 1e-12)
                err = np.abs(values[..., i] - model.channel(c)).max()
                assert err <= 0.5 * step + 1e-6 * max(1.0, abs(float(p.offset[i])) + float(p.scale[i])), c


def test_the_planes_of_ptm_hsh_and_rbf_take_at_most_half_again_relights_folders_of_them(icon, icon_site, tmp_path):
    doc = json.loads((icon_site / "manifest.json").read_text())
    ours = relights = 0
    for m in doc["models"]:
        if m["name"] in ("ptm", "hsh", "rbf"):
            ours += sum(output_bytes(icon_site / "planes" / f"{i['name']}_files") for i in m["images"])
            out = tmp_path / m["name"]
            assert main(["export", str(icon), "--format", "relight", "--model", m["name"], "-o", str(out)]) == 0
            relights += output_bytes(out)
    assert ours <= 1.5 * relights, (ours, relights)


def test_plane_images_encode_at_every_quality_quietly_and_with_optimised_tables_where_they_fit(capfd):
    noise = np.random.default_rng(0).integers(0, 256, (258, 258, 3), dtype=np.uint8)
    for q in planes.JPEG_QUALITIES:
        for fmt in (f"jpg{q}", f"ycc{q}", "png"):
            assert planes.decode(planes.encode(noise, fmt)).shape == noise.shape
    smooth = np.repeat(np.linspace(0, 255, 258).astype(np.uint8)[None, :, None], 258, 0).repeat(3, 2)
    standard = io.BytesIO()
    Image.fromarray(smooth).save(standard, "JPEG", quality=90, subsampling=0)
    assert len(planes.encode(smooth, "ycc90")) < len(standard.getvalue())
    assert capfd.readouterr().err == ""  # libjpeg says "Suspension not allowed here" where the tables overflow


def test_the_formats_are_chosen_on_pixels_that_decode_as_in_the_whole_image(icon):
    model = load_any_model(icon)
    big = enlarged_ptm(icon, 1000)
    for m, which in ((model, "hsh"), (big, "ptm")):
        check = planes._Check(m, which)
        p = planes.quantise(m, which)
        assert len(check.rows) * len(check.columns) <= (planes.CHECK_SIDE + planes.JPEG_BLOCK) ** 2
        for j in range(p.count):
            for fmt in ("jpg80", "ycc90", "jpg98"):
                whole = planes.decode(planes.encode(p.image(j), fmt))
                sample = planes.decode(planes.encode(check.planes(p).image(j), fmt))
                assert np.array_equal(check.sample(whole), sample), (which, j, fmt)


def test_the_export_asks_before_replacing_a_web_folder_and_refuses_a_foreign_one(icon, tmp_path, capsys):
    from cbm.fitting.formats.exr.modelfile import write_model

    small = tmp_path / "small.exr"
    write_model(small, enlarged_ptm(icon, 40), "float32")
    site = tmp_path / "site"
    assert main(["export", str(small), "--format", "web", "-o", str(site)]) == 0
    first = (site / "manifest.json").read_text()
    assert main(["export", str(small), "--format", "web", "-o", str(site)]) == 2
    assert "exists; give --force" in capsys.readouterr().err
    (site / "notes.txt").write_text("mine")
    assert main(["export", str(small), "--format", "web", "-o", str(site), "--force"]) == 2
    assert "notes.txt" in capsys.readouterr().err and (site / "notes.txt").read_text() == "mine"
    (site / "notes.txt").unlink()
    (site / "planes" / "stale.png").write_bytes(b"")
    assert main(["export", str(small), "--format", "web", "-o", str(site), "--force"]) == 0
    assert not (site / "planes" / "stale.png").exists() and (site / "manifest.json").read_text() == first
    assert main(["export", str(small), "--format", "web", "-o", str(tmp_path / "x.ptm")]) == 2
    assert "writes a folder" in capsys.readouterr().err


def test_serve_serves_a_web_folder_as_it_is_and_exports_any_other_model_first(icon, icon_site, tmp_path):
    from cbm.cli.web import site_for

    assert site_for(icon_site, tmp_path) == icon_site
    relight = tmp_path / "relight"
    assert main(["export", str(icon), "--format", "relight", "--model", "ptm", "-o", str(relight)]) == 0
    served = site_for(relight, tmp_path / "t")
    doc = json.loads((served / "manifest.json").read_text())
    assert [m["name"] for m in doc["models"]] == ["ptm"] and (served / "index.html").is_file()
    with pytest.raises(CbmError):
        site_for(tmp_path / "nothing", tmp_path / "u")


def test_serve_listens_on_localhost_and_answers_byte_ranges(icon_site, serve):
    url = serve(icon_site)
    assert url.startswith("http://127.0.0.1:")
    whole = (icon_site / "manifest.json").read_bytes()
    req = urllib.request.Request(url + "manifest.json", headers={"Range": "bytes=10-19"})
    with urllib.request.urlopen(req) as r:
        assert r.status == 206 and r.headers["Content-Range"] == f"bytes 10-19/{len(whole)}"
        assert r.read() == whole[10:20]
    req = urllib.request.Request(url + "manifest.json", headers={"Range": "bytes=-5"})
    with urllib.request.urlopen(req) as r:
        assert r.read() == whole[-5:]
    with urllib.request.urlopen(url + "js/main.js") as r:
        assert r.headers["Content-Type"].startswith("text/javascript")


# --------------------------------------------------------------------------------------------------
# the page


def test_every_models_saved_image_is_what_cbm_relight_writes(icon, icon_site, serve, page):
    model = load_any_model(icon)
    url = serve(icon_site)
    open_view(page, url)
    for which in ("ptm", "hsh", "rbf", "cbm"):
        for light in LIGHTS:
            show(page, f"#model={which}&light={light}")
            rmse, worst = differences(saved(page), relight(model, which, [light]))
            assert rmse <= 2.0 and worst <= 8, (which, light, rmse, worst)


def test_the_thesis_cbm_and_an_rgb_ptm_render_in_the_page(real_capture, tmp_path, serve, page, as_rgb_ptm):
    fitted = tmp_path / "thesis.exr"
    args = ["fit", str(real_capture), "--scale", "0.25", "--models", "ptm,cbm", "--cbm-variant", "thesis"]
    assert main([*args, "-o", str(fitted)]) == 0
    model = as_rgb_ptm(load_any_model(fitted))
    assert model.cbm_variant == "thesis" and model.ptm_form == "rgb"
    write_site(tmp_path / "site", model, progress=False)
    open_view(page, serve(tmp_path / "site"))
    for which in ("cbm", "ptm"):
        for light in LIGHTS[:2]:
            show(page, f"#model={which}&light={light}")
            rmse, worst = differences(saved(page), relight(model, which, [light]))
            assert rmse <= 2.0 and worst <= 8, (which, light, rmse, worst)


def test_the_page_renders_its_stored_planes_as_the_numpy_twin_does(icon, icon_site, serve, page):
    """The shaders' dequantising fetch and the page's tile decoding against numpy: the model of the
    folder's own full-size tiles, rendered by numpy, is the page's image to one level."""
    model = load_any_model(icon)
    stored = stored_model(icon_site, model)
    open_view(page, serve(icon_site))
    for which in ("cbm", "ptm"):
        for light in LIGHTS[:2]:
            show(page, f"#model={which}&light={light}")
            rmse, worst = differences(saved(page), relight(stored, which, [light]))
            assert worst <= 1 and rmse < 0.1, (which, light, rmse, worst)


def test_while_tiles_arrive_the_page_draws_the_whole_image_from_its_largest_single_tile(icon_site, serve, page):
    """The coarse level under tiles not yet in is the finest that is one tile, not a pixel."""
    doc = json.loads((icon_site / "manifest.json").read_text())
    sizes = planes.level_sizes(doc["width"], doc["height"])
    open_view(page, serve(icon_site))
    first = page.evaluate("cbm.pyramid.first")
    assert max(sizes[first]) <= 256 and (first == len(sizes) - 1 or max(sizes[first + 1]) > 256)


def test_the_split_view_shows_one_model_left_of_the_divider_and_the_other_right(icon_site, serve, page):
    open_view(page, serve(icon_site), "#model=cbm&light=0.3,0.3,0.9")
    cbm = saved(page)
    show(page, "#model=ptm&light=0.3,0.3,0.9")
    ptm = saved(page)
    show(page, "#model=cbm&split=ptm,0.5&light=0.3,0.3,0.9")
    split = saved(page)
    w = split.shape[1]
    at = int(np.floor(0.5 * w + 0.5))  # the page's Math.round
    assert np.array_equal(split[:, : at - 1], cbm[:, : at - 1])
    assert np.array_equal(split[:, at + 1 :], ptm[:, at + 1 :])
    assert (split[:, at - 1 : at + 1] == 255).all()  # the divider
    # the divider is dragged
    box = page.locator("#view").bounding_box()
    page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    page.mouse.down()
    page.mouse.move(box["x"] + box["width"] * 0.25, box["y"] + box["height"] / 2, steps=4)
    page.mouse.up()
    ready(page)
    assert abs(page.evaluate("cbm.state.split") - 0.25) < 0.02
    assert "split=ptm,0.25" in page.evaluate("location.hash")


def test_dragging_the_light_to_the_right_brightens_the_slopes_that_face_right(icon, icon_site, serve, page):
    model = load_any_model(icon)
    n = surface_normals(model, "cbm")
    lo, hi = np.quantile(n[..., 0], [0.2, 0.8])  # the fifth of the pixels facing most to the right, and to the left
    right, left = n[..., 0] >= hi, n[..., 0] <= lo
    open_view(page, serve(icon_site), "#model=cbm&light=0,0,1")
    box = page.locator("#view").bounding_box()
    cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2

    def drag_light(dx: float) -> np.ndarray:
        page.keyboard.down("Shift")
        page.mouse.move(cx, cy)
        page.mouse.down()
        page.mouse.move(cx + dx * 0.45 * min(box["width"], box["height"]), cy, steps=5)
        page.mouse.up()
        page.keyboard.up("Shift")
        ready(page)
        light = page.evaluate("cbm.state.lights[0]")
        assert light[0] * dx > 0.8 and abs(light[1]) < 0.05
        return saved(page).mean(axis=-1)

    gain = drag_light(1.0) - drag_light(-1.0)  # lit from the right, less lit from the left
    assert gain[right].mean() > gain[left].mean() + 10


def test_the_url_holds_the_view_and_a_link_opens_the_same_view(icon_site, serve, page, browser):
    url = serve(icon_site)
    open_view(page, url, "#model=hsh&light=0.5,0.1,0.86;-0.4,0.4,0.82&zoom=2&x=60&y=70&exposure=1.5")
    s = page.evaluate("cbm.state")
    assert s["model"] == "hsh" and len(s["lights"]) == 2 and s["zoom"] == 2 and (s["x"], s["y"]) == (60, 70)
    assert s["exposure"] == 1.5
    page.locator("#view").focus()
    page.keyboard.press("1")  # the first model of the list
    page.keyboard.press("a")  # a third light
    page.keyboard.press("ArrowLeft")
    ready(page)
    hash_ = page.evaluate("location.hash")
    state = page.evaluate("cbm.state")
    assert f"model={state['model']}" in hash_ and len(state["lights"]) == 3
    other = browser.new_page(viewport={"width": 1280, "height": 800})
    other.goto(url + "index.html" + hash_)
    ready(other)
    again = other.evaluate("cbm.state")
    for k in ("model", "view", "zoom", "exposure"):
        assert again[k] == state[k], k
    np.testing.assert_allclose(again["lights"], state["lights"], atol=1e-4)
    np.testing.assert_allclose([again["x"], again["y"]], [state["x"], state["y"]], atol=1e-3)
    other.close()


def enlarged_ptm(icon: Path, side: int) -> Model:
    """The icon's PTM enlarged to side x side (a smooth big model)."""
    import cv2

    small = load_any_model(icon)
    channels = {
        c: cv2.resize(small.channel(c), (side, side), interpolation=cv2.INTER_LINEAR)
        for c in small.channels
        if c.startswith("ptm.")
    }
    meta = {k: v for k, v in small.meta.items() if k not in ("hsh", "rbf", "cbm")}
    return Model(channels, meta)


def test_a_missing_tile_a_bad_manifest_and_no_webgl2_are_said_in_words(icon_site, tmp_path, serve, browser):
    broken = tmp_path / "broken"
    shutil.copytree(icon_site, broken)
    doc = json.loads((broken / "manifest.json").read_text())
    image = doc["models"][0]["images"][0]
    first = max(k for k, s in enumerate(planes.level_sizes(doc["width"], doc["height"])) if max(s) <= 256)
    (broken / "planes" / f"{image['name']}_files" / str(first) / f"0_0.{image['format']}").unlink()
    url = serve(broken)
    pg = browser.new_page()
    pg.goto(url + "index.html")
    pg.wait_for_selector("#message:not([hidden])")
    text = pg.inner_text("#message")
    assert "tile" in text and "404" in text and "export it again" in text
    (broken / "manifest.json").write_text("{ not json")
    pg.goto(url + "index.html")
    pg.wait_for_selector("#message:not([hidden])")
    assert "not valid JSON" in pg.inner_text("#message")
    bad_shader = tmp_path / "bad_shader"
    shutil.copytree(icon_site, bad_shader)
    doc["models"][0]["fragment"] += "\nthis is not GLSL;\n"
    (bad_shader / "manifest.json").write_text(json.dumps(doc))
    pg.goto(serve(bad_shader) + "index.html")
    pg.wait_for_selector("#message:not([hidden])")
    assert "shader does not compile on this browser" in pg.inner_text("#message")
    pg.close()
    pg = browser.new_page()
    pg.add_init_script("HTMLCanvasElement.prototype.getContext = function () { return null; };")
    pg.goto(serve(icon_site) + "index.html")
    pg.wait_for_selector("#message:not([hidden])")
    assert "WebGL2" in pg.inner_text("#message")
    pg.close()
