"""Applications of the colour-channel ICA (thesis §4.3.2-4.3.3): edges on the text component,
shadow masks from one photo, and their CLI commands."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from cbm.cli import main
from cbm.fitting.core.colour import linear_to_srgb
from cbm.fitting.core.errors import CbmError
from cbm.fitting.text import applications, benchmark


def _to_u8(rad: np.ndarray) -> np.ndarray:
    return np.round(linear_to_srgb(np.clip(rad, 0, 1).astype(np.float32)) * 255).astype(np.uint8)


def _cast_shadow_scene(h: int = 96, w: int = 128) -> tuple[np.ndarray, np.ndarray]:
    """Orange board textured in two chromatic directions, an elliptic cast shadow (x 0.4, same chromaticity)."""
    rng = np.random.default_rng(0)
    t1, t2 = benchmark._smooth_noise(rng, (h, w), 4.0), benchmark._smooth_noise(rng, (h, w), 2.0)
    albedo = np.array([0.55, 0.35, 0.20]) * np.exp(
        0.25 * t1[:, :, None] * np.array([1, -0.5, -0.5]) + 0.25 * t2[:, :, None] * np.array([-0.5, -0.5, 1])
    )
    yy, xx = np.mgrid[:h, :w]
    truth = (xx - 0.45 * w) ** 2 / (0.3 * w) ** 2 + (yy - 0.55 * h) ** 2 / (0.3 * h) ** 2 < 1
    shade = ndimage.gaussian_filter(np.where(truth, 0.4, 1.0), 1.0)
    return _to_u8(albedo * shade[:, :, None] + rng.normal(0, 0.003, albedo.shape)), truth


@pytest.fixture(scope="module")
def word_under_shadow(shadowed_word) -> tuple[np.ndarray, np.ndarray, int]:
    """The shadowed word with a sharp shadow edge (1 px) at a whole column."""
    return shadowed_word(width=1.0, snap_edge=True)


def test_shadow_mask_finds_cast_shadow():
    img, truth = _cast_shadow_scene()
    r = applications.shadow_mask(img)
    iou = (r.mask & truth).sum() / (r.mask | truth).sum()
    assert iou > 0.95, iou  # measured 0.986
    assert r.scores[r.index] == r.scores.max() and r.scores[r.index] > 0.5
    # the component is oriented so shadow is dark
    assert r.component[truth].mean() < r.component[~truth].mean()


def test_ica_edges_follow_text_not_shadow_boundary(word_under_shadow):
    img, text, edge = word_under_shadow
    e = applications.ica_edges(img)
    text_edges = text ^ ndimage.binary_erosion(text)
    near = ndimage.binary_dilation(text_edges, iterations=2)
    band = np.zeros_like(text)
    band[:, edge - 3 : edge + 4] = True

    def precision(m):
        return (m & near).sum() / max(int(m.sum()), 1)

    def recall(m):
        return (text_edges & ndimage.binary_dilation(m, iterations=2)).sum() / text_edges.sum()

    p_plain, p_ica = precision(e.plain), precision(e.ica)
    assert p_ica > p_plain + 0.03 and p_ica > 0.97, (p_plain, p_ica)  # measured 0.946 vs 0.986
    assert (e.plain & band & ~near).sum() > 5  # plain Canny traces the shadow boundary
    assert (e.ica & band & ~near).sum() <= 2  # the text component does not (measured 0)
    assert recall(e.ica) > 0.95 and recall(e.ica) > recall(e.plain)  # and it keeps the text in shadow


def test_canny_of_flat_and_black_images_is_empty():
    assert not applications.canny(np.zeros((20, 20))).any()
    assert not applications.canny(np.full((20, 20), 200.0)).any()


def test_cli_edges_and_shadow_mask(tmp_path, capsys, word_under_shadow):
    from cbm.fitting.core.images import read_image, write_png

    img, _, _ = word_under_shadow
    write_png(tmp_path / "w.png", img)
    assert (
        main(["edges", str(tmp_path / "w.png"), "-o", str(tmp_path / "e.png"), "--components", str(tmp_path / "ics")])
        == 0
    )
    pic = read_image(tmp_path / "e.png")
    assert pic.shape[1] > 3 * img.shape[1] and (tmp_path / "ics" / "ic_5.png").is_file()
    assert main(["edges", str(tmp_path / "w.png"), "-o", str(tmp_path / "m.png"), "--mask"]) == 0
    assert read_image(tmp_path / "m.png").shape == img.shape
    scene, truth = _cast_shadow_scene()
    write_png(tmp_path / "s.png", scene)
    assert (
        main(
            [
                "shadow-mask",
                str(tmp_path / "s.png"),
                "-o",
                str(tmp_path / "sm.png"),
                "--component",
                str(tmp_path / "c.png"),
            ]
        )
        == 0
    )
    mask = read_image(tmp_path / "sm.png")[:, :, 0] == 0
    assert (mask & truth).sum() / (mask | truth).sum() > 0.95 and (tmp_path / "c.png").is_file()
    capsys.readouterr()
    for cmd in ("edges", "shadow-mask"):
        assert main([cmd, str(tmp_path / "nope.png"), "-o", str(tmp_path / "x.png")]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "nope.png" in err
    write_png(tmp_path / "tiny.png", np.zeros((4, 4, 3), np.uint8))
    assert main(["shadow-mask", str(tmp_path / "tiny.png"), "-o", str(tmp_path / "x.png")]) == 2


def test_shadow_mask_rejects_grey_layout():
    with pytest.raises(CbmError, match="colour image"):
        applications.shadow_mask(np.zeros((20, 20)))
