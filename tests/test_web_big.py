"""Big models in the web page: a 2048x2048 PTM fetches only the tiles in view, a 4096x4096 one saves
at full resolution as ``cbm relight`` renders it (apart from tests/test_web.py, so that the two
files' tests run side by side on two workers)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from test_web import LIGHTS, differences, enlarged_ptm, fitted_icon, open_view, relight, saved, show

from cbm.web.site import write_site

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def icon(tmp_path_factory, real_capture) -> Path:
    """The bundled icon at half size, its PTM alone (what the big models are enlarged from)."""
    return fitted_icon(tmp_path_factory, real_capture, "ptm")


@pytest.fixture(scope="module")
def big_site(icon, tmp_path_factory):
    """A 2048x2048 PTM as a web folder."""
    site = tmp_path_factory.mktemp("big") / "site"
    write_site(site, enlarged_ptm(icon, 2048), progress=False)
    return site


def test_only_the_tiles_in_view_are_fetched(big_site, serve, page):
    doc = json.loads((big_site / "manifest.json").read_text())
    open_view(page, serve(big_site))
    fetched = page.evaluate("cbm.cache.fetched")
    positions = {u.split("_files/")[1].rsplit(".", 1)[0] for u in fetched}
    assert len(positions) <= 40
    # 1:1 at the top left corner: the full level's tiles that meet the view, and no others
    before = len(fetched)
    show(page, "#model=ptm&zoom=1&x=300&y=200&light=0,0,1")
    rect = page.evaluate("cbm.viewRect(cbm.gl.canvas.width, cbm.gl.canvas.height).rect")
    top = doc["levels"] - 1
    new = page.evaluate("cbm.cache.fetched")[before:]
    full = [u for u in new if f"_files/{top}/" in u]
    assert full
    for u in full:
        c, r = (int(v) for v in u.rsplit("/", 1)[1].split(".")[0].split("_"))
        assert c * 256 < rect[2] and (c + 1) * 256 > rect[0] and r * 256 < rect[3] and (r + 1) * 256 > rect[1], u
    width, height = page.evaluate("[cbm.gl.canvas.width, cbm.gl.canvas.height]")
    assert len({u.rsplit("/", 1)[1] for u in full}) <= (width // 256 + 2) * (height // 256 + 2)


def test_a_4096_pixel_model_saves_at_full_resolution_as_cbm_relight_renders(icon, tmp_path, serve, page):
    model = enlarged_ptm(icon, 4096)
    write_site(tmp_path / "site", model, progress=False)
    open_view(page, serve(tmp_path / "site"))
    for light in LIGHTS:
        show(page, f"#model=ptm&light={light}")
        got = saved(page, timeout=300_000)
        assert got.shape == (4096, 4096, 3)
        rmse, worst = differences(got, relight(model, "ptm", [light]))
        assert rmse <= 2.0 and worst <= 8, (light, rmse, worst)
