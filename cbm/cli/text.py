"""Commands of thesis chapter 4: binarize, eval-text, inscription, edges, shadow-mask."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from cbm.cli.command import CAPTURE, COMPONENTS_DIR, IMAGE, JSON, SCALE, Command, UsageError, arg, out, require_suffix
from cbm.fitting.text.methods import METHODS


def grey_png(c: np.ndarray) -> np.ndarray:
    """A (H, W) 0-255 float image as an 8-bit grey RGB picture."""
    return np.repeat(np.round(c).astype(np.uint8)[:, :, None], 3, axis=2)


def write_components(folder: Path, components: list[np.ndarray]) -> None:
    """Write each independent component (0-255 floats) as ``folder/ic_K.png``."""
    from cbm.fitting.core.images import write_png

    folder.mkdir(parents=True, exist_ok=True)
    for k, c in enumerate(components):
        write_png(folder / f"ic_{k}.png", grey_png(c))


def run_binarize(a: argparse.Namespace) -> int:
    from cbm.fitting.core.images import read_image, write_png
    from cbm.fitting.text import binarize

    if a.method != "ica" and (a.explain or a.sheet is not None):
        raise UsageError("--explain and --sheet show the picker's choice: they go with --method ica (the default)")
    if a.sheet is not None:
        require_suffix(a.sheet, "--sheet", (".png",), "the candidates' sheet is a PNG")
    img = read_image(a.image)
    if a.method == "ica":
        from cbm.fitting.text import picker

        ranking = picker.rank(img)
        chosen = ranking.best
        mask = chosen.mask
        if a.components is not None:
            write_components(a.components, binarize.components(img))
        if a.explain:
            print(picker.explain(ranking))
        if a.sheet is not None:
            write_png(a.sheet, picker.sheet(img, ranking))
            print(f"wrote {a.sheet} (the {min(picker.SHEET_TOP, len(ranking.candidates))} best candidates)")
        note = f"{chosen.source}, {chosen.polarity.value} text"
    elif a.method in binarize.SEPARATING:
        comps = binarize.components(img, "fastica" if a.method == "ica-thesis" else "svd")
        choice = binarize.choose(comps)
        mask = choice.mask
        if a.components is not None:
            write_components(a.components, comps)
        note = f"component {choice.component} of {len(comps)}, {choice.polarity.value} text"
    else:
        if a.components is not None:
            raise UsageError("--components is only for --method ica, ica-thesis or bss (the baselines have none)")
        mask = binarize.baseline(img, a.method)
        note = a.method
    write_png(a.out, binarize.to_png(mask))
    print(f"wrote {a.out} ({note}; {100 * mask.mean():.1f}% text pixels)")
    return 0


def run_eval_text(a: argparse.Namespace) -> int:
    import json
    import shutil

    from cbm.fitting.text import benchmark, binarize, segment

    if a.n < 1:
        raise UsageError(f"--n {a.n}: need at least one image per group")
    names = binarize.METHODS if a.methods is None else tuple(m.strip() for m in a.methods.split(",") if m.strip())
    unknown = [m for m in names if m not in binarize.METHODS]
    if unknown or not names:
        raise UsageError(f"--methods {a.methods}: choose from {', '.join(binarize.METHODS)}")
    methods = {m: segment.method(m) for m in names}
    if a.kaist is not None:
        return _eval_kaist(a, methods)
    if a.sheet is not None or a.categories is not None:
        raise UsageError("--sheet and --categories go with --kaist FOLDER")
    groups = benchmark.WIDE_GROUPS if a.wide else benchmark.GROUPS
    samples = benchmark.generate(a.n, a.seed, groups)
    result = benchmark.evaluate(samples, methods, benchmark.WIDE_GROUPS if a.wide else benchmark.MAIN_GROUPS)
    ocr = (
        None
        if shutil.which("tesseract")
        else ("OCR word accuracy (Table 4.2) is not reported: no OCR engine (tesseract) is installed.")
    )
    if a.json:
        print(
            json.dumps(
                {
                    "benchmark": "wide" if a.wide else "table 4.1",
                    "n_per_group": a.n,
                    "seed": a.seed,
                    "methods": result,
                    "thesis": benchmark.THESIS_TABLE,
                    "ocr": ocr,
                },
                indent=1,
            )
        )
    else:
        print(benchmark.format_table(result, a.n, a.seed, ocr, wide=a.wide))
    return 0


#: the worst-crops sheet ``eval-text --kaist`` writes unless told where
DEFAULT_SHEET = "kaist_worst.png"


def _eval_kaist(a: argparse.Namespace, methods: dict) -> int:
    import json

    from cbm.fitting.core.images import write_png
    from cbm.fitting.text import benchmark, kaist

    sheet = a.sheet if a.sheet is not None else Path(DEFAULT_SHEET)
    require_suffix(sheet, "--sheet", (".png",), "the contact sheet is a PNG")
    cats = None if a.categories is None else tuple(c.strip() for c in a.categories.split(",") if c.strip())
    data = kaist.read_kaist(a.kaist, cats)
    if not data.crops:
        raise UsageError(f"{a.kaist}: no word crops (every photo lacks its image or mask)")
    result = kaist.evaluate(data.crops, methods)
    write_png(sheet, kaist.worst_sheet(result, data.crops))
    if a.json:
        per = {
            m: {
                "precision": float(v[:, 0].mean()),
                "recall": float(v[:, 1].mean()),
                "f": float(v[:, 2].mean()),
                "under_20": float(np.mean(v[:, 2] < 20)),
            }
            for m, v in result.scores.items()
        }
        doc = {"crops": len(data.crops), "unmarked_boxes": data.unmarked, "skipped": data.skipped, "methods": per}
        print(json.dumps({**doc, "worst_crops_sheet": str(sheet)}, indent=1))
    else:
        print(kaist.format_table(result, data.crops, benchmark.LABELS))
        if data.unmarked:
            print(f"{data.unmarked} word boxes left out: their mask marks no text")
        if data.skipped:
            more = " ..." if len(data.skipped) > 5 else ""
            print(f"{len(data.skipped)} photos skipped: {'; '.join(data.skipped[:5])}{more}")
        print(f"worst crops per method: {sheet}")
    return 0


def run_inscription(a: argparse.Namespace) -> int:
    from cbm.fitting.capture.load import load_capture
    from cbm.fitting.core.images import write_png
    from cbm.fitting.text import binarize, inscription

    if a.n_components < 1:
        raise UsageError(f"--n {a.n_components}: need at least one component")
    cap = load_capture(a.capture, a.scale)
    res = inscription.separate(cap, a.n_components)
    write_png(a.out, grey_png(res.text_image))
    if a.mask is not None:
        write_png(a.mask, binarize.to_png(res.choice.mask))
    if a.components is not None:
        write_components(a.components, res.components)
    print(
        f"wrote {a.out} (component {res.choice.component} of {len(res.components)} from {cap.n_lights} photos, "
        f"{res.choice.polarity.value} text)"
    )
    return 0


def run_edges(a: argparse.Namespace) -> int:
    from cbm.fitting.core.images import read_image, write_png
    from cbm.fitting.text import applications

    img = read_image(a.image)
    e = applications.ica_edges(img)
    write_png(a.out, applications.edges_png(e.ica) if a.mask else applications.edges_picture(img, e))
    if a.components is not None:
        write_components(a.components, e.components)
    print(f"wrote {a.out} (Canny {int(e.plain.sum())} edge pixels, ICA component {e.index} + Canny {int(e.ica.sum())})")
    return 0


def run_shadow_mask(a: argparse.Namespace) -> int:
    from cbm.fitting.core.images import read_image, write_png
    from cbm.fitting.text import applications, binarize

    r = applications.shadow_mask(read_image(a.image))
    write_png(a.out, binarize.to_png(r.mask))
    if a.component is not None:
        write_png(a.component, grey_png(binarize.stretch(r.component)))
    print(f"wrote {a.out} (component {r.index} of 3; {100 * r.mask.mean():.1f}% in shadow)")
    return 0


COMMANDS = (
    Command(
        "binarize",
        "binarize scene text (ICA of the colour channels)",
        "Binarize a word image (a word box with a small margin): black text on white. 'ica' (default) "
        "separates the R, G, B channels into independent components, thresholds each by Otsu, adds plain "
        "thresholds of seven colour channels, and keeps the mask a picker trained on real photos expects "
        "best; 'ica-thesis' keeps the component a connected-component classifier trained on generated "
        "words finds most text-like (thesis §4.2); 'bss' does that with second-order (SVD) separation; the "
        "others are the grey-level baselines of Table 4.1.",
        (
            "cbm binarize word.jpg -o word_mask.png",
            "cbm binarize word.jpg -o word_mask.png --components out/ics",
            "cbm binarize word.jpg -o word_otsu.png --method otsu",
            "cbm binarize word.jpg -o word_mask.png --explain --sheet candidates.png",
        ),
        (
            IMAGE,
            out("mask PNG to write (text 0, background 255)"),
            arg("--method", default="ica", choices=METHODS),
            arg(
                "--components",
                type=Path,
                default=None,
                metavar="DIR",
                help="also write the independent components to DIR (ic_0..2.png from sRGB, ic_3..5.png from "
                "linear values)",
            ),
            arg(
                "--explain",
                action="store_true",
                help="print the candidates the picker ranked and the features that made the winner win",
            ),
            arg(
                "--sheet",
                type=Path,
                default=None,
                metavar="PNG",
                help="also draw the image above the picker's six best candidates, each with its rank, score and source",
            ),
        ),
        run_binarize,
    ),
    Command(
        "eval-text",
        "Table 4.1 on generated word images",
        "Generate word images with known masks (shadow, reflection, specular, and the thesis's failure "
        "cases) and print pixel precision, recall and F-score of every method beside the thesis's numbers "
        "on ICDAR 2003; with --wide, the wider benchmark of chapter 4's setting (no thesis numbers); or, "
        "with --kaist, score the word crops of real photos (the KAIST Scene Text Database: each word box "
        "with 10% of its height around it) and show the worst.",
        (
            "cbm eval-text",
            "cbm eval-text --n 50 --seed 3 --json",
            "cbm eval-text --wide   # cast shadows, highlights, relief, rough grounds; both polarities",
            "cbm eval-text --kaist KAIST/English --sheet worst.png",
            "cbm eval-text --kaist KAIST/English --categories '(E.S)A-shadow' --methods ica,otsu",
        ),
        (
            arg("--n", type=int, default=25, help="images per group (default 25)"),
            arg(
                "--seed",
                type=int,
                default=0,
                help="benchmark seed (default 0; the picker and the classifier were trained on 1000)",
            ),
            arg(
                "--wide",
                action="store_true",
                help="the wider benchmark instead of Table 4.1's groups: cast shadows across the letters, "
                "highlights, engraved and embossed letters lit from the side, rough grounds; both polarities, "
                "letters 18-80 px high, loosely or tightly framed",
            ),
            arg(
                "--kaist",
                type=Path,
                default=None,
                metavar="FOLDER",
                help="score real photos instead: the word boxes of the KAIST Scene Text Database under FOLDER "
                "(its XML, photos and masks)",
            ),
            arg("--categories", default=None, help="with --kaist: comma-separated category folders to score"),
            arg(
                "--sheet",
                type=Path,
                default=None,
                metavar="PNG",
                help=f"with --kaist: where to write the worst crops of each method (default {DEFAULT_SHEET})",
            ),
            arg("--methods", default=None, help=f"comma-separated methods (default all: {', '.join(METHODS)})"),
            JSON,
        ),
        run_eval_text,
    ),
    Command(
        "inscription",
        "bring out inscribed text from a multi-light capture",
        "ICA over the grey photos of a multi-light capture (PCA-reduced to --n components while whitening); "
        "write the most text-like component, text dark (thesis §4.3.1).",
        (
            "cbm inscription photos/dirs.lp -o text.png",
            "cbm inscription photos/dirs.lp -o text.png --mask text_mask.png --components out/ics --scale 0.5",
        ),
        (
            CAPTURE,
            out("PNG of the chosen component"),
            arg("--mask", type=Path, default=None, help="also write its binarization (text 0, background 255)"),
            COMPONENTS_DIR,
            arg("--n", dest="n_components", type=int, default=3, help="components to separate (default 3)"),
            SCALE,
        ),
        run_inscription,
    ),
    Command(
        "edges",
        "Canny edges on the text's independent component",
        "Canny on the grey image and on the most text-like independent component of the R, G, B channels "
        "(thesis §4.3.2, Fig. 4.19): the component has cast shadows separated out, so its edges follow the "
        "text. Hysteresis thresholds 0.5 and 1 x the Otsu threshold of each input, after a 1-pixel Gaussian "
        "blur.",
        ("cbm edges word.jpg -o edges.png", "cbm edges word.jpg -o edges_mask.png --mask --components out/ics"),
        (
            IMAGE,
            out("PNG to write: image | Canny | ICA + Canny side by side (or, with --mask, the ICA edges alone)"),
            arg("--mask", action="store_true", help="write only the ICA + Canny edge mask (white edges on black)"),
            COMPONENTS_DIR,
        ),
        run_edges,
    ),
    Command(
        "shadow-mask",
        "shadow mask of a single photo (ICA of log R, G, B)",
        "Separate log R, log G, log B into independent components; the one following log-luminance and not "
        "log-chromaticity is the shadow, split by Otsu (thesis §4.3.3, Fig. 4.20). Writes black shadows on "
        "white.",
        (
            "cbm shadow-mask photo.jpg -o shadow.png",
            "cbm shadow-mask photo.jpg -o shadow.png --component shadow_ic.png",
        ),
        (
            IMAGE,
            out("mask PNG to write (shadow 0, lit 255)"),
            arg("--component", type=Path, default=None, help="also write the shadow component (grey, shadow dark)"),
        ),
        run_shadow_mask,
    ),
)
