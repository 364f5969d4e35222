"""Text segmentation (thesis chapter 4): ICA, thresholds against slow references, the binarizer, CLI."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from cbm.cli import main
from cbm.fitting.core.errors import CbmError
from cbm.fitting.text import benchmark, binarize, ica, segment, threshold

# ---------------------------------------------------------------------------------------------- ICA


def _sources(n: int = 20000, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 200, n)
    return np.stack([np.sin(t), np.sign(np.sin(0.37 * t)), rng.laplace(size=n)])


@pytest.mark.parametrize("variant", ["symmetric", "deflation"])
def test_fastica_recovers_known_sources(variant):
    s = _sources()
    a = np.random.default_rng(2).normal(size=(3, 3))
    x = a @ s + np.array([[3.0], [-1.0], [0.5]])
    r = ica.fastica(x, variant=variant, seed=0)
    assert r.converged
    assert ica.match_sources(r.sources, s).min() > 0.99
    np.testing.assert_allclose(r.mixing @ r.sources + r.mean[:, None], x, atol=1e-9)
    np.testing.assert_allclose(r.unmixing @ (x - r.mean[:, None]), r.sources, atol=1e-9)
    np.testing.assert_allclose(np.cov(r.sources, bias=True), np.eye(3), atol=1e-9)  # unit variance, 1/N


def test_fastica_reduces_many_mixtures_and_svd_bss_separates():
    s = _sources()
    a = np.random.default_rng(3).normal(size=(8, 3))  # 8 mixtures of 3 sources
    r = ica.fastica(a @ s, n_components=3)
    assert r.sources.shape == (3, s.shape[1]) and ica.match_sources(r.sources, s).min() > 0.99
    b = ica.svd_bss(a[:3] @ s)  # smooth sources: lag-1 statistics differ
    assert ica.match_sources(b.sources, s).min() > 0.99


def test_fastica_is_seeded_and_rejects_bad_input():
    x = np.random.default_rng(4).normal(size=(3, 3)) @ _sources(4000)
    np.testing.assert_array_equal(ica.fastica(x, seed=5).sources, ica.fastica(x, seed=5).sources)
    with pytest.raises(CbmError, match="constant"):
        ica.fastica(np.ones((3, 100)))
    with pytest.raises(CbmError, match="NaN"):
        ica.fastica(np.full((3, 10), np.nan))


# ----------------------------------------------------------------------------------------- thresholds


def _brute(hist: np.ndarray, kind: str) -> int:
    i = np.arange(len(hist), dtype=float)
    best, best_t = None, 0
    for t in range(len(hist) - 1):
        h1, h2 = hist[: t + 1], hist[t + 1 :]
        w1, w2 = h1.sum(), h2.sum()
        if kind == "otsu":
            if w1 == 0 or w2 == 0:
                val = 0.0
            else:
                m1, m2 = (h1 * i[: t + 1]).sum() / w1, (h2 * i[t + 1 :]).sum() / w2
                val = w1 * w2 * (m1 - m2) ** 2
            better = best is None or val > best
        else:
            if w1 == 0 or w2 == 0:
                continue
            m1, m2 = (h1 * i[: t + 1]).sum() / w1, (h2 * i[t + 1 :]).sum() / w2
            v1 = (h1 * (i[: t + 1] - m1) ** 2).sum() / w1
            v2 = (h2 * (i[t + 1 :] - m2) ** 2).sum() / w2
            if v1 <= 1e-12 or v2 <= 1e-12:
                continue
            p1, p2 = w1 / hist.sum(), w2 / hist.sum()
            val = (
                1 + 2 * (p1 * np.log(np.sqrt(v1)) + p2 * np.log(np.sqrt(v2))) - 2 * (p1 * np.log(p1) + p2 * np.log(p2))
            )
            better = best is None or val < best - 1e-12
        if better:
            best, best_t = val, t
    return best_t


@pytest.mark.parametrize("seed", range(6))
def test_otsu_and_kittler_match_brute_force(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(4, 24))
    hist = np.round(rng.uniform(0, 30, n) * (rng.random(n) > 0.2))
    hist[rng.integers(n)] += 5
    hist[-1 - rng.integers(n // 2)] += 5
    assert threshold.otsu_threshold(hist) == _brute(hist, "otsu")
    assert threshold.kittler_threshold(hist) == _brute(hist, "kittler")


def test_bimodal_threshold_separates_modes():
    rng = np.random.default_rng(0)
    img = np.concatenate([rng.normal(60, 8, 500), rng.normal(190, 12, 1500)])
    truth = np.arange(img.size) < 500
    for method in ("otsu", "kittler"):
        t = threshold.global_threshold(img, method)  # any split in the empty gap is optimal
        assert np.mean(threshold.apply(img, t, "dark") == truth) > 0.999


def _slow_local(img: np.ndarray, window: int):
    r = window // 2
    pad = np.pad(img, r, mode="symmetric")  # = scipy.ndimage 'reflect'
    m = np.empty_like(img)
    s = np.empty_like(img)
    for y in range(img.shape[0]):
        for x in range(img.shape[1]):
            patch = pad[y : y + window, x : x + window]
            m[y, x], s[y, x] = patch.mean(), patch.std()
    return m, s


@pytest.mark.parametrize("window", [3, 15])
def test_niblack_sauvola_match_per_pixel_loop(window):
    img = np.random.default_rng(1).uniform(0, 255, (9, 13))
    m, s = _slow_local(img, window)
    np.testing.assert_allclose(threshold.niblack_threshold(img, window), m - 0.2 * s, atol=1e-8)
    np.testing.assert_allclose(threshold.sauvola_threshold(img, window), m * (1 + 0.5 * (s / 128 - 1)), atol=1e-8)
    with pytest.raises(CbmError, match="odd"):
        threshold.niblack_threshold(img, 4)


# ---------------------------------------------------------------------------------------- binarizer


@pytest.fixture(scope="module")
def word(shadowed_word) -> tuple[np.ndarray, np.ndarray]:
    """Dark red word on a textured green board, a soft cast shadow over its right half: the 8-bit
    image and the true text mask."""
    img, text, _ = shadowed_word(width=2.0)
    return img, text


def test_binarizer_extracts_shadowed_word(word):
    img, truth = word
    p, r, f = benchmark.scores(segment.binarize(img, "ica"), truth)
    assert f > 90, (p, r, f)
    # the shadow defeats a global threshold on grey (why the thesis separates components)
    assert benchmark.scores(segment.binarize(img, "otsu"), truth)[2] < f


def test_features_tell_text_from_blob(word):
    img, truth = word
    clf = binarize.default_classifier()
    blob = np.zeros_like(truth)
    blob[:, : truth.shape[1] // 2] = True
    assert clf.score(binarize.cc_features(truth))[0] > clf.score(binarize.cc_features(blob))[0]
    assert binarize.cc_features(np.zeros_like(truth)).shape == (len(binarize.FEATURES),)


def test_classifier_found_relative_to_package(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert binarize.TextClassifier.load().weights.shape == (len(binarize.FEATURES),)


def test_benchmark_deterministic_and_target_holds():
    a, b = benchmark.make_sample(0, "specular", 3), benchmark.make_sample(0, "specular", 3)
    np.testing.assert_array_equal(a.image, b.image)
    samples = benchmark.generate(6, seed=0, groups=benchmark.MAIN_GROUPS)
    res = benchmark.evaluate(samples, {m: segment.method(m) for m in binarize.METHODS})
    for g in benchmark.MAIN_GROUPS:
        for proposed in ("ica", "ica-thesis", "bss"):
            assert all(res[proposed][g]["f"] > res[m][g]["f"] for m in binarize.BASELINES), (proposed, g)


def test_the_wider_benchmark_has_both_polarities_many_sizes_and_loose_and_tight_framings():
    samples = benchmark.generate(6, seed=0, groups=benchmark.WIDE_GROUPS)
    again = benchmark.make_sample(0, "relief", 4)
    np.testing.assert_array_equal(again.image, samples[2 * 6 + 4].image)
    for g in benchmark.WIDE_GROUPS:
        group = [s for s in samples if s.group == g]
        assert {s.kind for s in group} == {"dark text", "light text"}, g
    heights = [np.ptp(np.nonzero(s.mask)[0]) for s in samples]
    framing = [s.mask.shape[0] / max(h, 1) for s, h in zip(samples, heights)]
    assert min(heights) < 25 and max(heights) > 50  # letters of many sizes
    assert min(framing) < 1.6 and max(framing) > 3.0  # word boxes and words photographed with room around
    # the words the picker is trained on are other words than the held-out ones
    trained = benchmark.make_sample(benchmark.TRAINING_SEED, "relief", 4)
    assert trained.image.shape != again.image.shape or not np.array_equal(trained.image, again.image)


def test_on_words_it_was_not_trained_on_the_default_leads_the_thesis_pipeline_and_the_baselines():
    """The wider benchmark's held-out words (seed 0; the picker saw seed 1000's): the default
    binarizer ahead of the thesis's pipeline and of Otsu, Sauvola and Kittler over the four groups."""
    samples = benchmark.generate(4, seed=0, groups=benchmark.WIDE_GROUPS)
    names = ("ica", "ica-thesis", "otsu", "sauvola", "kittler")
    res = benchmark.evaluate(samples, {m: segment.method(m) for m in names}, benchmark.WIDE_GROUPS)
    f = {m: res[m]["overall"]["f"] for m in names}
    assert all(f["ica"] > f[m] for m in names[1:]), f


def test_explain_ranks_the_candidates_and_splits_the_winners_lead_among_its_features(word):
    from cbm.fitting.text import picker

    img, _ = word
    ranking = picker.rank(img)
    assert np.all(np.diff(ranking.scores) <= 0) and np.array_equal(ranking.best.mask, picker.pick(img).mask)
    parts = picker.contributions(ranking.picker, ranking.features[0], ranking.features[1])
    assert sum(parts.values()) == pytest.approx(float(ranking.scores[0] - ranking.scores[1]), abs=1e-9)
    text = picker.explain(ranking, top=5)
    lines = text.splitlines()
    assert lines[0].startswith("candidates ranked by the picker (5 best of 40)")
    assert ranking.best.source in lines[2] and "it won by" in text
    sheet = picker.sheet(img, ranking, top=3)
    assert sheet.ndim == 3 and sheet.shape[0] > 4 * max(img.shape[0], picker.SHEET_HEIGHT)


# ---------------------------------------------------------------------------------------------- CLI


def _text_percent(printed: str) -> float:
    """The text share a ``cbm binarize`` line reports: "wrote OUT (...; 20.2% text pixels)"."""
    match = re.search(r"; (\d+\.\d)% text pixels\)$", printed.strip())
    assert match, printed
    return float(match.group(1))


def test_cli_binarize_writes_mask_and_components(tmp_path, capsys, word):
    from cbm.fitting.core.images import read_image, write_png

    img, truth = word
    write_png(tmp_path / "w.png", img)
    assert (
        main(
            ["binarize", str(tmp_path / "w.png"), "-o", str(tmp_path / "m.png"), "--components", str(tmp_path / "ics")]
        )
        == 0
    )
    printed = capsys.readouterr().out
    assert printed.startswith(f"wrote {tmp_path / 'm.png'} (") and " text; " in printed
    m = read_image(tmp_path / "m.png")
    assert m.shape[:2] == truth.shape and set(np.unique(m)) <= {0, 255}
    assert benchmark.scores(m[..., 0] == 0, truth)[2] > 90  # text 0, background 255: the word, as the library finds it
    assert _text_percent(printed) == pytest.approx(100 * (m[..., 0] == 0).mean(), abs=0.05)
    ics = sorted((tmp_path / "ics").glob("ic_*.png"))
    assert [p.name for p in ics] == [f"ic_{k}.png" for k in range(6)]
    assert all(read_image(p).shape == img.shape for p in ics)
    assert main(["binarize", str(tmp_path / "w.png"), "-o", str(tmp_path / "s.png"), "--method", "sauvola"]) == 0
    printed = capsys.readouterr().out
    assert printed.startswith(f"wrote {tmp_path / 's.png'} (sauvola; ")
    s = read_image(tmp_path / "s.png")
    assert s.shape[:2] == truth.shape and set(np.unique(s)) <= {0, 255}
    assert _text_percent(printed) == pytest.approx(100 * (s[..., 0] == 0).mean(), abs=0.05)


def test_cli_errors(tmp_path, capsys, word):
    from cbm.fitting.core.images import write_png

    def one_line(*words):
        err = capsys.readouterr().err
        assert err.startswith("cbm: ") and err.count("\n") == 1, err
        assert all(w in err for w in words), (words, err)

    assert main(["binarize", str(tmp_path / "nope.png"), "-o", str(tmp_path / "m.png")]) == 2
    one_line(str(tmp_path / "nope.png"), "not found")
    write_png(tmp_path / "tiny.png", np.zeros((4, 4, 3), np.uint8))
    assert main(["binarize", str(tmp_path / "tiny.png"), "-o", str(tmp_path / "m.png")]) == 2
    one_line("too small")
    write_png(tmp_path / "flat.png", np.full((20, 20, 3), 90, np.uint8))
    assert main(["binarize", str(tmp_path / "flat.png"), "-o", str(tmp_path / "m.png")]) == 2
    one_line("constant")
    img, _ = word
    write_png(tmp_path / "w.png", img)
    assert (
        main(
            [
                "binarize",
                str(tmp_path / "w.png"),
                "-o",
                str(tmp_path / "m.png"),
                "--method",
                "otsu",
                "--components",
                str(tmp_path / "c"),
            ]
        )
        == 2
    )
    one_line("--components is only for --method ica, ica-thesis or bss")
    assert not (tmp_path / "c").exists()
    assert main(["eval-text", "--n", "0"]) == 2
    one_line("--n 0: need at least one image per group")
    assert main(["inscription", str(tmp_path / "none.lp"), "-o", str(tmp_path / "i.png")]) == 2
    one_line(str(tmp_path / "none.lp"), "not found")
    with pytest.raises(SystemExit) as exc:  # argparse: the usage, and the value it refuses
        main(["binarize", str(tmp_path / "w.png"), "-o", str(tmp_path / "m.png"), "--method", "magic"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: cbm binarize") and "argument --method: invalid choice: 'magic'" in err, err
    assert not (tmp_path / "m.png").exists() and not (tmp_path / "i.png").exists()


def test_cli_binarize_explains_its_choice_and_draws_the_best_candidates(tmp_path, capsys, word):
    from cbm.fitting.core.images import read_image, write_png

    img, _ = word
    write_png(tmp_path / "w.png", img)
    args = ["binarize", str(tmp_path / "w.png"), "-o", str(tmp_path / "m.png")]
    assert main([*args, "--explain", "--sheet", str(tmp_path / "top.png")]) == 0
    printed = capsys.readouterr().out
    ranked = printed.splitlines()[2]  # the winner's line: rank 1, its score, polarity, share, source
    source = re.search(r"\(([^;]*), (dark|light) text;", printed.splitlines()[-1]).group(1)
    assert ranked.split()[0] == "1" and ranked.endswith(source), printed
    assert "it won by" in printed and read_image(tmp_path / "top.png").shape[0] > 6 * img.shape[0]
    assert main([*args, "--method", "otsu", "--explain"]) == 2
    assert "go with --method ica" in capsys.readouterr().err


def test_cli_eval_text_json(capsys):
    assert main(["eval-text", "--n", "1", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert set(d["methods"]) == set(binarize.METHODS)
    assert set(d["methods"]["ica"]) == {*benchmark.GROUPS, "overall"}


def test_cli_inscription_on_real_capture(tmp_path, capsys, real_capture):
    from cbm.fitting.core.images import read_image

    out = tmp_path / "t.png"
    assert (
        main(
            [
                "inscription",
                str(real_capture),
                "-o",
                str(out),
                "--scale",
                "0.25",
                "--mask",
                str(tmp_path / "m.png"),
                "--components",
                str(tmp_path / "c"),
            ]
        )
        == 0
    )
    printed = capsys.readouterr().out
    assert re.match(
        rf"wrote {re.escape(str(out))} \(component [0-2] of 3 from 72 photos, (dark|light) text\)", printed
    ), printed
    text, mask = read_image(out), read_image(tmp_path / "m.png")
    assert text.shape == mask.shape == (99, 100, 3)  # 402x395 photos at a quarter
    assert np.ptp(text, axis=-1).max() == 0 and text.std() > 1.0  # a grey picture with something in it
    assert set(np.unique(mask)) == {0, 255}
    ics = sorted((tmp_path / "c").glob("ic_*.png"))
    assert [p.name for p in ics] == ["ic_0.png", "ic_1.png", "ic_2.png"]
    assert all(read_image(p).shape == text.shape for p in ics)


def test_grey_input_gives_one_component_per_representation(word):
    img, truth = word
    g = np.repeat(benchmark.grey(img).round().astype(np.uint8)[:, :, None], 3, axis=2)  # R = G = B: rank 1
    comps = binarize.components(g)
    assert comps.shape == (2, *truth.shape)
    assert segment.binarize(g).shape == truth.shape
