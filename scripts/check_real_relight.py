"""Render real relight / OpenLIME folders at a few lights to PNG and compare with relight's formulas.

usage: python scripts/check_real_relight.py FOLDER... [--light LX,LY,LZ]... [--out DIR]

Each folder (the plain layout, deepzoom or tarzoom) is opened with
:func:`cbm.fitting.formats.loader.load_any_model` and rendered with
:func:`cbm.fitting.models.reference.render` (values * 255, clipped, rounded).  Beside it, the folder
is evaluated here, independently of the package: info.json and the plane JPEGs read straight with
json and Pillow (the rbf basis from info.json's "basis" or materials.bin), and relight's C++
rendering (``src/rti.cpp``: ``Material::dequantize``, ``lightWeightsPtm`` / ``Hsh`` / ``Rbf``,
``render``) written out from its formulas:

    coeff  = 255 ((b / 255) - bias) scale
    ptm    rgb: out_k = sum_t w_t coeff_{3t+k}, w = 1, x, y, x^2, xy, y^2;
           lrgb: out_k = (sum_t w_t coeff_{3+t} / 255) * byte_k
    hsh    the same with the 9 HSH functions at theta = min(acos lz, pi/2 - 0.01), phi = atan2(ly, lx)
    rbf    w_i = exp(-|L - l_i|^2 / sigma^2), normalised, w <= 0.001 dropped, renormalised;
           out_k = sum_i w_i mean_ik + sum_p coeff_p sum_i w_i E_pik, E = (B - 127) / range_p
    bilinear  the same, with the weights of the four nodes around ((lx + ly) / s, (ly - lx) / s),
           s = |lx| + |ly| + |lz|, on a grid of resolution x resolution over [-1, 1]^2 (OpenLIME's BLN)
    out = clamp(int(out), 0, 255)

The light is normalised; x is image right, y image top, z toward the viewer; the PNG's first row is
the folder's first row (the top).  Default lights: (0, 0, 1) and (0.5, 0.5, 0.707).  Writes
DIR/<folder name>_<lx>_<ly>_<lz>.png (cbm's render) and prints the largest and mean difference
from the independent evaluation in 8-bit levels.
"""

from __future__ import annotations

import argparse
import io
import json
import math
import sys
from pathlib import Path

import light_options  # scripts/ is on sys.path when a script runs
import numpy as np
from PIL import Image

from cbm.fitting.core.errors import CbmError
from cbm.fitting.core.images import write_png
from cbm.fitting.core.lights import make_light
from cbm.fitting.formats.loader import load_any_model
from cbm.fitting.models.reference import render


def plane_image(folder: Path, j: int, width: int, height: int) -> Image.Image:
    """Plane image j: plane_j.jpg, or a deepzoom pyramid's (plane_j.dzi) full-size tiles pasted
    at their places, their overlap cut (the highest level folder is full size, as OpenLIME reads it)."""
    if (folder / f"plane_{j}.jpg").is_file():
        return Image.open(folder / f"plane_{j}.jpg").convert("RGB")
    if (folder / f"plane_{j}.tzi").is_file():  # tarzoom: the tiles' JPEGs one after another
        index = json.loads((folder / f"plane_{j}.tzi").read_text())
        size, offsets = index["tilesize"], index["offsets"]
        cols, rows = -(-width // size), -(-height // size)
        first = len(offsets) - 1 - cols * rows  # the full-size level's tiles come last
        body = (folder / f"plane_{j}.tzb").read_bytes()
        out = Image.new("RGB", (width, height))
        for y in range(rows):
            for x in range(cols):
                k = first + y * cols + x
                with Image.open(io.BytesIO(body[offsets[k] : offsets[k + 1]])) as im:
                    out.paste(im.convert("RGB"), (x * size, y * size))
        return out
    dzi = (folder / f"plane_{j}.dzi").read_text()
    size = int(dzi.split('TileSize="')[1].split('"')[0])
    over = int(dzi.split('Overlap="')[1].split('"')[0])
    files = folder / f"plane_{j}_files"
    full = files / str(max(int(p.name) for p in files.iterdir() if p.name.isdigit()))
    out = Image.new("RGB", (width, height))
    for tile in full.iterdir():
        x, y = (int(v) for v in tile.stem.split("_"))
        with Image.open(tile) as im:
            left, top = (over if x else 0), (over if y else 0)
            out.paste(im.crop((left, top, left + size, top + size)), (x * size, y * size))
    return out


def read_folder(folder: Path) -> tuple[dict, np.ndarray, np.ndarray | None]:
    """info.json, the planes (H, W, P) uint8 and the rbf basis bytes ((P + 1) * N * 3,) or None."""
    info = json.loads((folder / "info.json").read_text())
    n = info["nplanes"]
    planes = []
    for j in range((n + 2) // 3):
        with plane_image(folder, j, info["width"], info["height"]) as im:
            planes.append(np.asarray(im))
    planes = np.concatenate(planes, axis=-1)[..., :n]
    basis = None
    if info["type"] in ("rbf", "bilinear"):
        if "basis" in info:
            basis = np.asarray(info["basis"], np.float64)
        else:
            basis = np.fromfile(folder / "materials.bin", np.uint8).astype(np.float64)
    return info, planes, basis


def ptm_weights(lx: float, ly: float, n: int) -> list[float]:
    return [1.0, lx, ly, lx * lx, lx * ly, ly * ly][:n]


def hsh_weights(lx: float, ly: float) -> list[float]:
    lz = math.sqrt(max(0.0, 1.0 - lx * lx - ly * ly))
    phi = math.atan2(ly, lx)
    if phi < 0:
        phi += 2 * math.pi
    theta = min(math.acos(lz), math.pi / 2 - 0.01)
    cp, ct = math.cos(phi), math.cos(theta)
    ct2 = ct * ct
    s = math.sqrt(ct - ct2)
    pi, sq = math.pi, math.sqrt
    return [
        1 / sq(2 * pi),
        sq(6 / pi) * (cp * s),
        sq(3 / (2 * pi)) * (-1 + 2 * ct),
        sq(6 / pi) * (s * math.sin(phi)),
        sq(30 / pi) * (math.cos(2 * phi) * (-ct + ct2)),
        sq(30 / pi) * (cp * (-1 + 2 * ct) * s),
        sq(5 / (2 * pi)) * (1 - 6 * ct + 6 * ct2),
        sq(30 / pi) * ((-1 + 2 * ct) * s * math.sin(phi)),
        sq(30 / pi) * ((-ct + ct2) * math.sin(2 * phi)),
    ]


def relight_render(info: dict, planes: np.ndarray, basis: np.ndarray | None, light) -> np.ndarray:
    """relight's C++ ``Rti::render`` at ``light``: (H, W, 3) uint8."""
    v = np.asarray(light, np.float64)
    lx, ly = v[:2] / np.linalg.norm(v)
    n = info["nplanes"]
    mat = info["materials"][0]
    scale, bias = mat["scale"], mat["bias"]
    coeff = np.stack([255.0 * (planes[..., p] / 255.0 - bias[p]) * scale[p] for p in range(n)], axis=-1)
    out = np.zeros(planes.shape[:2] + (3,))
    if info["type"] in ("rbf", "bilinear"):
        nl = np.array([lx, ly, math.sqrt(max(0.0, 1 - lx * lx - ly * ly))])
        if info["type"] == "bilinear":  # OpenLIME's BLN.lightWeights: a grid over an octahedral map
            r = info["resolution"]
            s = np.abs(nl).sum()
            x, y = ((nl[0] + nl[1]) / s + 1) / 2 * (r - 1), ((nl[1] - nl[0]) / s + 1) / 2 * (r - 1)
            sx, sy = min(r - 2, max(0, math.floor(x))), min(r - 2, max(0, math.floor(y)))
            dx, dy = x - sx, y - sy
            w = np.zeros(r * r)
            for cx, cy, k in (
                (0, 0, (1 - dx) * (1 - dy)),
                (1, 0, dx * (1 - dy)),
                (0, 1, (1 - dx) * dy),
                (1, 1, dx * dy),
            ):
                w[sx + cx + (sy + cy) * r] += k
        else:
            lights = np.asarray(info["lights"], np.float64).reshape(-1, 3)
            w = np.exp(-np.sum((nl - lights) ** 2, axis=1) / info["sigma"] ** 2)
            w /= w.sum()
            w[w <= 0.001] = 0.0
            w /= w.sum()
        b = basis.reshape(n + 1, len(w), 3)
        lw = np.empty((n + 1, 3))
        lw[0] = w @ b[0]
        for p in range(1, n + 1):
            lw[p] = w @ ((b[p] - 127.0) / mat["range"][p - 1])
        out[:] = lw[0]
        for p in range(n):
            out += coeff[..., p : p + 1] * lw[p + 1]
    elif info["colorspace"] == "lrgb":
        lw = ptm_weights(lx, ly, n - 3)
        lum = sum(lw[p - 3] * coeff[..., p] for p in range(3, n)) / 255.0
        out = lum[..., None] * planes[..., :3]
    else:
        lw = ptm_weights(lx, ly, n // 3) if info["type"] == "ptm" else hsh_weights(lx, ly)
        for k in range(3):
            out[..., k] = sum(lw[p // 3] * coeff[..., p] for p in range(k, n, 3))
    return np.clip(np.trunc(out), 0, 255).astype(np.uint8)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("folders", nargs="+", type=Path, metavar="FOLDER")
    light_options.add_light_options(p)
    a = p.parse_args(argv)
    lights = light_options.lights(a)
    try:
        for folder in a.folders:
            model = load_any_model(folder)
            which = model.models[0]
            info, planes, basis = read_folder(folder)
            h, w = planes.shape[:2]
            print(f"{folder}: {w}x{h}, {info['type']}/{info['colorspace']}, {info['nplanes']} planes -> cbm {which}")
            for light in lights:
                got = np.round(np.clip(render(model, which, [make_light(light)]), 0, 1) * 255).astype(np.uint8)
                want = relight_render(info, planes, basis, light)
                name = light_options.png_name(folder.name, light)
                write_png(a.out / name, got)
                d = np.abs(got.astype(int) - want)
                print(
                    f"  light {light}: mean {got.mean():.1f}, against relight's formula max {d.max()}, "
                    f"mean {d.mean():.3f}, {np.mean(d > 1):.3%} beyond 1 level -> {a.out / name}"
                )
    except CbmError as exc:
        print(f"check_real_relight: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
