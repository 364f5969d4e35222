"""The relight / OpenLIME web format ("image" layout): a folder of ``info.json`` and ``plane_N.jpg``.

The layout, as relight writes and reads it (``src/cli/rtibuilder.cpp`` saveJSON, ``src/rti.cpp``
load, loadData and render) and OpenLIME shows it (``src/ShaderRTI.js``, ``src/LayerRTI.js``)::

    info.json     {"width": W, "height": H, "format": "jpg", "type": "ptm" | "hsh" | "rbf",
                   "colorspace": "rgb" | "lrgb" | "mrgb", "nplanes": P,
                   "lights": [x0, y0, z0, x1, ...]  (unit vectors: x right, y up, z to the viewer),
                   "sigma": s  (rbf), "quality": q,
                   "materials": [{"scale": [P], "bias": [P], "range": [P] (rbf)}],   exactly one
                   "basis": [(P + 1) * N * 3 bytes]  (rbf)}
    plane_j.jpg   j = 0 .. ceil(P / 3) - 1: coefficient planes 3j, 3j+1, 3j+2 in its R, G, B;
                  W x H, rows top first
    materials.bin the rbf basis, the same bytes, in files from before relight put it in info.json

A coefficient plane's byte ``b`` is the coefficient ``(b - 255 bias) * scale`` in 0..255 pixel
units (relight's ``Material::dequantize``).  The rbf basis is ``[P + 1][N lights][R, G, B]`` bytes,
C order: plane 0 is the mean (its value the byte, 0..255), plane p >= 1 is component p - 1,
``(B - 127) / range[p - 1]``.  What the types hold and how they render:
:mod:`cbm.fitting.formats.relight.display_relight`.

Read: ptm in rgb (9 or 18 planes) or lrgb (6 or 9), hsh in rgb (12 or 27), rbf in mrgb (1 to
:data:`~cbm.fitting.models.model.RBF_MAX_PLANES`), bilinear in mrgb (as rbf, its basis on a
``resolution`` x ``resolution`` grid of light directions instead of the capture's lights).
Refused, each with one line naming what was found: the tiled layouts but deepzoom, tarzoom and
itarzoom (those three are read, by :mod:`cbm.fitting.formats.relight.tiles`; IIP/TIFF, zoomify: no
``plane_0.jpg``), the ycc and mycc colour spaces, the sh, h and dmd types, several materials, an rbf
without a basis, planes whose size is not the header's, and JSON that is not an object of the right types and sane
sizes (every size is checked against the files before anything is allocated from it).

Written (:func:`write_relight`): the same layout, the basis in info.json, JPEGs at
:data:`QUALITY` with no chroma subsampling (4:4:4; colour space rgb as YCbCr JPEGs, the others as
RGB JPEGs with no colour transform, as relight does), into a temporary sibling folder renamed
over the target only once complete.

Quantisation (:func:`quantise_planes`, :func:`quantise_basis`) as relight's ``minmaxMaterial`` /
``finalizeMaterial``: per plane ``min``, ``max`` = the 0.25 % and 99.75 % quantiles of its
coefficients, ``scale = (max - min) / 255``, ``bias = -min / (max - min)``, the byte the nearest
(relight truncates); the basis with ``range_p = 127 / max |E_p|``.

Longer than 500 lines on purpose: the layout is described once, above its reader and its writer,
which check every field against it (every size against the files before anything is allocated).
"""

from __future__ import annotations

import io
import json
import math
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cbm.fitting.core.atomic import atomic_folder
from cbm.fitting.core.errors import CbmError, ModelFileError
from cbm.fitting.core.images import jpeg_bytes
from cbm.fitting.formats.relight import tiles
from cbm.fitting.models.model import RBF_MAX_PLANES
from cbm.fitting.models.rbf_basis import GRID_RESOLUTIONS

INFO = "info.json"
MATERIALS_BIN = "materials.bin"
#: the JPEG quality planes are written at (relight's default too)
QUALITY = 95
#: the coefficient quantiles a plane's byte range spans (relight's default -Q 0.995)
QUANTILE = 0.0025
#: coefficient planes each type and colour space may have, and the colour spaces of each type
PLANE_COUNTS = {
    ("ptm", "rgb"): (9, 18),
    ("ptm", "lrgb"): (6, 9),
    ("hsh", "rgb"): (12, 27),
    ("rbf", "mrgb"): tuple(range(1, RBF_MAX_PLANES + 1)),
    ("bilinear", "mrgb"): tuple(range(1, RBF_MAX_PLANES + 1)),
}
SUPPORTED_TYPES = ("ptm", "hsh", "rbf", "bilinear")
#: relight types this reader knows but does not read
OTHER_TYPES = {"sh": "spherical harmonics", "h": "H-basis", "dmd": "DMD"}
OTHER_COLORSPACES = {"ycc": "YCbCr planes", "mycc": "YCoCg planes"}
#: the files of the tiled layouts cbm does not read (deepzoom, tarzoom and itarzoom it does:
#: :mod:`cbm.fitting.formats.relight.tiles`), and their names
TILED_MARKERS = (
    ("plane_0.tif", "IIP (tiled TIFF)"),
    ("plane_0.tiff", "IIP (tiled TIFF)"),
    ("plane_0", "zoomify/google"),
)
#: the names a folder may hold to be taken for a relight folder (that a write may replace)
RELIGHT_NAMES = re.compile(
    r"info\.json|plane_\d+(\.(jpg|png|dzi|tzi|tzb|tif|tiff)|_files)?|planes\.(tzi|tzb)|materials\.(bin|png)"
    r"|error\.png|normals\.(jpg|png)|means\.png"
)
#: bounds on what a header may claim, checked before allocating
MAX_INFO_BYTES = 256 << 20
MAX_SIDE = 65500
MAX_LIGHTS = 10000
#: a JPEG codes at most this many pixels a byte (at least 2 bits an 8x8 block a component)
MAX_PIXELS_PER_BYTE = 256


@dataclass(frozen=True)
class RelightFile:
    """One relight folder's content, rows top first.

    type : "ptm", "hsh" or "rbf";  colorspace : "rgb", "lrgb" or "mrgb";
    planes : (H, W, P) uint8 coefficient planes;  scale, bias : (P,) float64 (info.json's materials);
    lights : (N, 3) as in info.json, or None;  sigma : the rbf Gaussian width (None elsewhere);
    range : (P,) the rbf basis scales;  basis : (P + 1, N, 3) uint8 rbf basis bytes;
    quality : the JPEG quality info.json states;  colorprofile : info.json's "colorprofile" or None;
    resolution : a bilinear type's grid side (its basis (P + 1, R * R, 3): the grid's nodes, not
    lights), None for the others;  layout : how its plane images are stored, "image" (plane_N.jpg) or a tiled one
    (:data:`cbm.fitting.formats.relight.tiles.LAYOUTS`).
    """

    type: str
    colorspace: str
    planes: np.ndarray
    scale: np.ndarray
    bias: np.ndarray
    lights: np.ndarray | None = None
    sigma: float | None = None
    range: np.ndarray | None = None
    basis: np.ndarray | None = None
    quality: int | None = None
    colorprofile: str | None = None
    extra: dict = field(default_factory=dict)
    layout: str = "image"
    resolution: int | None = None

    @property
    def shape(self) -> tuple[int, int]:
        return self.planes.shape[0], self.planes.shape[1]

    @property
    def width(self) -> int:
        return self.planes.shape[1]

    @property
    def height(self) -> int:
        return self.planes.shape[0]

    @property
    def nplanes(self) -> int:
        return self.planes.shape[2]

    @property
    def njpegs(self) -> int:
        return (self.nplanes + 2) // 3

    def coeffs(self) -> np.ndarray:
        """(H, W, P) float32 coefficients, ``(b - 255 bias) * scale`` (0..255 units), in double."""
        return dequantise(self.planes, self.scale, self.bias)

    def basis_values(self) -> tuple[np.ndarray, np.ndarray]:
        """The rbf mean (N, 3) in 0..255 and components (P, N, 3) dequantised, float64."""
        if self.basis is None or self.range is None:
            raise ValueError("only an rbf has a basis")
        b = self.basis.astype(np.float64)
        return b[0], (b[1:] - 127.0) / np.asarray(self.range, np.float64)[:, None, None]


def dequantise(planes: np.ndarray, scale, bias) -> np.ndarray:
    scale = np.asarray(scale, np.float64)
    bias = np.asarray(bias, np.float64)
    with np.errstate(over="ignore"):  # an absurd scale gives inf, refused by check_coefficients
        return ((planes - 255.0 * bias) * scale).astype(np.float32)


def _check(rf: RelightFile) -> None:
    p = rf.planes
    if not isinstance(p, np.ndarray) or p.dtype != np.uint8 or p.ndim != 3 or 0 in p.shape:
        raise ValueError("RelightFile.planes must be an (H, W, P) uint8 array")
    n = p.shape[2]
    counts = PLANE_COUNTS.get((rf.type, rf.colorspace))
    if counts is None or n not in counts:
        raise ValueError(f"a relight {rf.type}/{rf.colorspace} of {n} planes is not written")
    for name in ("scale", "bias"):
        v = np.asarray(getattr(rf, name), np.float64)
        if v.shape != (n,) or not np.all(np.isfinite(v)):
            raise ValueError(f"RelightFile.{name} must be {n} finite numbers")
    if rf.lights is not None:
        lights = np.asarray(rf.lights)
        if lights.ndim != 2 or lights.shape[1] != 3 or not np.all(np.isfinite(lights)):
            raise ValueError("RelightFile.lights must be (N, 3) finite")
    if rf.type == "rbf":
        if rf.lights is None or rf.basis is None or rf.range is None or rf.sigma is None:
            raise ValueError("an rbf needs lights, sigma, range and basis")
        lights = np.asarray(rf.lights)
        b = np.asarray(rf.basis)
        if b.dtype != np.uint8 or b.shape != (n + 1, len(lights), 3):
            raise ValueError(f"RelightFile.basis must be ({n + 1}, {len(lights)}, 3) uint8, got {b.shape} {b.dtype}")
        r = np.asarray(rf.range, np.float64)
        if r.shape != (n,) or not np.all(np.isfinite(r)) or np.any(r == 0):
            raise ValueError(f"RelightFile.range must be {n} finite non-zero numbers")
        if not (math.isfinite(rf.sigma) and rf.sigma > 0):
            raise ValueError("RelightFile.sigma must be positive")


# --------------------------------------------------------------------------------------------------
# quantisation


def quantise_planes(
    coeffs: np.ndarray, grid: tuple[np.ndarray, np.ndarray] | None = None, quantile: float = QUANTILE
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(H, W, P) coefficients (0..255 units) -> planes (H, W, P) uint8, scale (P,), bias (P,).

    Per plane, ``lo``, ``hi`` = its ``quantile`` and ``1 - quantile`` quantiles (relight's; values
    outside are clipped), ``scale = (hi - lo) / 255``, ``bias = -lo / (hi - lo)``, byte =
    ``round(c / scale + 255 bias)`` clipped to 0..255.  ``grid`` = (scale, bias) of the folder the
    coefficients came from is kept for each plane whose values all lie on it (within 0.05 of a
    byte), so an imported folder is written back with the same bytes.
    """
    c = np.asarray(coeffs, np.float64)
    if not np.all(np.isfinite(c)):
        raise CbmError("the coefficients hold NaN or infinite values; the model is damaged, refit it")
    n = c.shape[-1]
    flat = c.reshape(-1, n)
    scale = np.empty(n)
    bias = np.empty(n)
    kept = np.zeros(n, bool)
    if grid is not None:
        gs, gb = (np.asarray(g, np.float64).reshape(-1) for g in grid)
        if gs.shape == gb.shape == (n,):
            for p in range(n):
                if gs[p] != 0 and np.isfinite(gs[p]) and np.isfinite(gb[p]):
                    pos = flat[:, p] / gs[p] + 255.0 * gb[p]
                    if np.all(np.abs(pos - np.round(pos)) < 0.05) and pos.min() > -0.5 and pos.max() < 255.5:
                        scale[p], bias[p], kept[p] = gs[p], gb[p], True
    step = max(1, len(flat) // 1_000_000)  # quantiles from at most about a million pixels
    for p in np.flatnonzero(~kept):
        lo, hi = np.quantile(flat[::step, p], [quantile, 1.0 - quantile])
        if not hi - lo > 1e-6 * max(1.0, abs(lo), abs(hi)):  # a constant plane: a span of one level around it
            lo, hi = lo - 0.5, lo + 0.5
        scale[p], bias[p] = (hi - lo) / 255.0, -lo / (hi - lo)
    q = np.clip(np.round(flat / scale + 255.0 * bias), 0, 255).astype(np.uint8)
    return q.reshape(c.shape), scale, bias


def quantise_basis(
    mean: np.ndarray, components: np.ndarray, range_: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The rbf basis bytes (P + 1, N, 3) and ``range`` (P,) of a mean (N, 3) in 0..255 and unit
    components (P, N, 3): mean byte = round(mean), component byte = round(127 + range_p E_p) with
    ``range_p = 127 / max |E_p|`` (relight's), or the given ``range_`` where the components lie on it."""
    mean = np.asarray(mean, np.float64)
    comps = np.asarray(components, np.float64)
    n = comps.shape[0]
    peak = np.abs(comps.reshape(n, -1)).max(axis=1)
    rng = 127.0 / np.where(peak > 0, peak, 1.0)
    if range_ is not None:
        given = np.asarray(range_, np.float64).reshape(-1)
        if given.shape == (n,):
            for p in range(n):
                pos = 127.0 + given[p] * comps[p]
                if (
                    given[p] > 0
                    and np.all(np.abs(pos - np.round(pos)) < 0.05)
                    and pos.min() > -0.5
                    and pos.max() < 255.5
                ):
                    rng[p] = given[p]
    out = np.empty((n + 1,) + mean.shape, np.uint8)
    out[0] = np.clip(np.round(mean), 0, 255)
    out[1:] = np.clip(np.round(127.0 + rng[:, None, None] * comps), 0, 255)
    return out, rng


# --------------------------------------------------------------------------------------------------
# JPEG planes


def _encode_jpeg(rgb: np.ndarray, colorspace: str, quality: int) -> bytes:
    return jpeg_bytes(rgb, quality, ycc=colorspace == "rgb")


def _jpeg_groups(planes: np.ndarray) -> list[np.ndarray]:
    """The (H, W, 3) images of the planes, three to a JPEG (the last padded with zeros)."""
    h, w, n = planes.shape
    out = []
    for j in range((n + 2) // 3):
        img = np.zeros((h, w, 3), np.uint8)
        part = planes[..., 3 * j : 3 * j + 3]
        img[..., : part.shape[2]] = part
        out.append(img)
    return out


def jpeg_planes(planes: np.ndarray, colorspace: str, quality: int = QUALITY) -> np.ndarray:
    """``planes`` as they read back after :func:`write_relight` (JPEG encoded and decoded)."""
    from PIL import Image

    out = np.empty_like(planes)
    for j, img in enumerate(_jpeg_groups(planes)):
        with Image.open(io.BytesIO(_encode_jpeg(img, colorspace, quality))) as im:
            dec = np.asarray(im.convert("RGB"))
        k = min(3, planes.shape[2] - 3 * j)
        out[..., 3 * j : 3 * j + k] = dec[..., :k]
    return out


# --------------------------------------------------------------------------------------------------
# writing


def info_document(rf: RelightFile, quality: int = QUALITY) -> dict:
    """The info.json of ``rf`` (keys in relight's order)."""
    doc: dict = {"width": rf.width, "height": rf.height, "format": "jpg", "type": rf.type, "colorspace": rf.colorspace}
    if rf.sigma is not None:
        doc["sigma"] = float(rf.sigma)
    if rf.lights is not None:
        doc["lights"] = [round(float(v), 6) for v in np.asarray(rf.lights, np.float64).reshape(-1)]
    doc["nplanes"] = rf.nplanes
    doc["quality"] = int(quality)
    if rf.colorprofile is not None:
        doc["colorprofile"] = rf.colorprofile
    if rf.basis is not None:
        doc["basis"] = np.asarray(rf.basis, np.uint8).reshape(-1).tolist()
    material: dict = {}
    if rf.range is not None:
        material["range"] = [float(v) for v in rf.range]
    material["scale"] = [float(v) for v in rf.scale]
    material["bias"] = [float(v) for v in rf.bias]
    doc["materials"] = [material]
    doc.update({k: v for k, v in rf.extra.items() if k not in doc})
    return doc


def _writable_target(folder: Path) -> None:
    """Refuse a target that is a file, or a non-empty folder that is not a relight folder."""
    if not folder.exists() and not folder.is_symlink():
        return
    if not folder.is_dir() or folder.is_symlink():
        raise CbmError(
            f"{folder}: exists and is not a folder; a relight export writes a folder (info.json, plane_N.jpg)"
        )
    names = sorted(p.name for p in folder.iterdir())
    if not names:
        return
    if INFO not in names:
        raise CbmError(f"{folder}: a folder that is not empty and holds no info.json; give a new or empty folder")
    foreign = [n for n in names if not RELIGHT_NAMES.fullmatch(n)]
    if foreign:
        raise CbmError(
            f"{folder}: holds {foreign[0]!r}, not only a relight folder's files; give a new or empty folder "
            "(cbm replaces a relight folder whole)"
        )


def write_relight(folder: str | Path, rf: RelightFile, quality: int = QUALITY, layout: str = "image") -> None:
    """Write ``rf`` as a relight folder, atomically: into a temporary sibling folder, renamed over
    ``folder`` when complete (an existing relight folder is replaced whole; a non-empty folder of
    anything else is refused).  ``layout``: ``image`` (plane_N.jpg) or ``deepzoom`` (each plane
    image a tile pyramid, :func:`cbm.fitting.formats.relight.tiles.write_deepzoom`)."""
    if layout not in ("image", "deepzoom"):
        raise ValueError(f"--layout {layout}: cbm writes the image and deepzoom layouts")
    _check(rf)
    folder = Path(folder)
    _writable_target(folder)
    with atomic_folder(folder) as tmp:
        groups = _jpeg_groups(rf.planes)
        if layout == "deepzoom":
            tiles.write_deepzoom(tmp, groups, lambda img: _encode_jpeg(img, rf.colorspace, quality))
        for j, img in enumerate(groups if layout == "image" else ()):
            (tmp / f"plane_{j}.jpg").write_bytes(_encode_jpeg(img, rf.colorspace, quality))
        (tmp / INFO).write_text(json.dumps(info_document(rf, quality)), encoding="utf-8")


# --------------------------------------------------------------------------------------------------
# reading


class _Info:
    """Typed access to info.json's fields, each failure one line naming the field."""

    def __init__(self, doc: dict, where: Path):
        self.doc, self.where = doc, where

    def fail(self, msg: str) -> ModelFileError:
        return ModelFileError(f"{self.where}: {msg}")

    def string(self, key: str, required: bool = True) -> str | None:
        v = self.doc.get(key)
        if v is None and not required:
            return None
        if not isinstance(v, str):
            raise self.fail(f"info.json's {key!r} is {_shown(v)}, not a string")
        return v

    def integer(self, key: str, lo: int, hi: int) -> int:
        v = self.doc.get(key)
        if isinstance(v, float) and v.is_integer():
            v = int(v)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(f"info.json's {key!r} is {_shown(v)}, not a whole number")
        if not lo <= v <= hi:
            raise self.fail(f"info.json's {key!r} is {v}, outside {lo}..{hi}")
        return v

    def numbers(self, obj: dict, key: str, n: int, what: str) -> np.ndarray:
        v = obj.get(key)
        if not isinstance(v, list):
            raise self.fail(f"info.json's {what} is {_shown(v)}, not a list of {n} numbers")
        if len(v) != n:
            raise self.fail(f"info.json's {what} holds {len(v)} values for {n} planes")
        return self._finite(v, what)

    def _finite(self, v: list, what: str) -> np.ndarray:
        if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
            raise self.fail(f"info.json's {what} holds values that are not numbers")
        a = np.asarray(v, np.float64)
        if not np.all(np.isfinite(a)):
            raise self.fail(f"info.json's {what} holds NaN or infinite values")
        return a

    def lights(self) -> np.ndarray:
        v = self.doc.get("lights")
        if not isinstance(v, list) or not v or len(v) % 3:
            raise self.fail(f"info.json's 'lights' is {_shown(v)}, not a flat list of x, y, z triples")
        if len(v) > 3 * MAX_LIGHTS:
            raise self.fail(f"info.json lists {len(v) // 3} lights; at most {MAX_LIGHTS} are read")
        a = self._finite(v, "'lights'").reshape(-1, 3)
        if np.any(np.all(a == 0, axis=1)):  # (a norm would overflow on 1e308s)
            raise self.fail("info.json's 'lights' holds a zero vector")
        return a


def _shown(v) -> str:
    if v is None:
        return "missing"
    text = json.dumps(v)
    return text if len(text) <= 24 else text[:24] + "..."


def _info_path(path: Path) -> tuple[Path, Path]:
    if path.is_dir():
        return path, path / INFO
    return path.parent, path


def _load_info(folder: Path, info: Path) -> dict:
    if not info.is_file():
        raise ModelFileError(f"{folder}: no info.json; a relight folder holds info.json and plane_N.jpg")
    size = info.stat().st_size
    if size > MAX_INFO_BYTES:
        raise ModelFileError(f"{info}: {size / 1e6:.0f} MB; an info.json of a relight folder is far smaller")
    try:
        doc = json.loads(info.read_bytes().decode("utf-8"))
    except (ValueError, UnicodeDecodeError, RecursionError):
        raise ModelFileError(f"{info}: not valid JSON; the folder is damaged") from None
    if not isinstance(doc, dict):
        raise ModelFileError(f"{info}: holds a JSON {type(doc).__name__}, not an object; not a relight info.json")
    return doc


def _tiled_layout(folder: Path) -> str | None:
    for name, layout in TILED_MARKERS:
        if (folder / name).exists():
            return f"{layout} ({name})"
    return None


def _plane_header(path: Path, w: int, h: int):
    """Open ``path`` lazily and check it is a W x H RGB JPEG; the open image."""
    from PIL import Image

    if not path.is_file():
        raise ModelFileError(f"{path}: missing; the folder's nplanes needs it")
    size = path.stat().st_size
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            im = Image.open(path)
    except (OSError, Image.DecompressionBombError, ValueError) as exc:
        raise ModelFileError(f"{path}: not a readable image ({exc})") from None
    if im.format != "JPEG":
        im.close()
        raise ModelFileError(f"{path}: a {im.format} image, not a JPEG")
    if im.size != (w, h):
        im.close()
        raise ModelFileError(f"{path}: {im.size[0]}x{im.size[1]}, but info.json says {w}x{h}")
    if im.mode != "RGB":
        im.close()
        raise ModelFileError(f"{path}: a {im.mode} JPEG; relight planes are RGB JPEGs")
    if w * h > MAX_PIXELS_PER_BYTE * size + (1 << 16):
        im.close()
        raise ModelFileError(f"{path}: {size} bytes cannot hold a {w}x{h} JPEG; the file is truncated")
    return im


def _decode(im, path: Path) -> np.ndarray:
    from PIL import Image

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            im.load()
        return np.asarray(im)
    except (OSError, Image.DecompressionBombError, ValueError, SyntaxError) as exc:
        raise ModelFileError(f"{path}: the JPEG does not decode ({exc}); the file is damaged") from None
    finally:
        im.close()


def read_relight(path: str | Path) -> RelightFile:
    """Read a relight folder (or its info.json); see the module docstring for what is refused."""
    folder, info = _info_path(Path(path))
    doc = _load_info(folder, info)
    r = _Info(doc, folder)
    kind = r.string("type")
    if kind in OTHER_TYPES:
        raise r.fail(f"a relight '{kind}' ({OTHER_TYPES[kind]}) file; cbm reads the ptm, hsh, rbf and bilinear types")
    if kind not in SUPPORTED_TYPES:
        raise r.fail(f"info.json's type {kind!r} is not a relight type cbm reads (ptm, hsh, rbf, bilinear)")
    if "yccplanes" in doc and doc.get("colorspace") is None:
        raise r.fail("'yccplanes' without a colorspace: a mycc file, not supported; refit it as mrgb")
    space = r.string("colorspace")
    if space in OTHER_COLORSPACES:
        raise r.fail(f"colorspace '{space}' ({OTHER_COLORSPACES[space]}) is not supported; cbm reads rgb, lrgb, mrgb")
    if (kind, space) not in PLANE_COUNTS:
        known = ", ".join(f"{t}/{c}" for t, c in PLANE_COUNTS)
        raise r.fail(f"a {kind} in colorspace {space!r} is not read; cbm reads {known}")
    fmt = doc.get("format", "jpg")
    if fmt not in ("jpg", "jpeg"):
        raise r.fail(f"planes in format {_shown(fmt)}; cbm reads JPEG planes (format 'jpg')")
    layout = tiles.layout_of(folder)
    if layout == "image" and not (folder / "plane_0.jpg").is_file():
        other = _tiled_layout(folder)
        if other is not None:
            raise r.fail(
                f"a tiled layout, {other}, with no plane_0.jpg; cbm reads the plain layout (plane_N.jpg), "
                "deepzoom, tarzoom and itarzoom"
            )
        raise r.fail("no plane_0.jpg; a relight folder holds info.json and plane_N.jpg (or a tiled layout of them)")
    w = r.integer("width", 1, MAX_SIDE)
    h = r.integer("height", 1, MAX_SIDE)
    counts = PLANE_COUNTS[(kind, space)]
    n = r.integer("nplanes", 1, 10_000)
    if n not in counts:
        allowed = f"{counts[0]} to {counts[-1]}" if len(counts) > 2 else " or ".join(map(str, counts))
        raise r.fail(f"a {kind}/{space} of {n} planes; cbm reads {allowed}")
    mats = doc.get("materials")
    if not isinstance(mats, list) or not mats:
        raise r.fail(f"info.json's 'materials' is {_shown(mats)}, not a list of one material")
    if len(mats) != 1:
        raise r.fail(f"{len(mats)} materials; cbm reads files with one (as relight does since 2021)")
    mat = mats[0]
    if not isinstance(mat, dict):
        raise r.fail("info.json's material is not an object")
    scale = r.numbers(mat, "scale", n, "materials scale")
    bias = r.numbers(mat, "bias", n, "materials bias")
    lights = r.lights() if (kind == "rbf" or doc.get("lights") is not None) else None
    sigma = rng = basis = resolution = None
    if kind in ("rbf", "bilinear"):
        if kind == "rbf":
            s = doc.get("sigma")
            if isinstance(s, bool) or not isinstance(s, (int, float)) or not (math.isfinite(s) and s > 0):
                raise r.fail(f"info.json's 'sigma' is {_shown(s)}, not a positive number")
            sigma, nodes, what = float(s), len(lights), "lights"
        else:
            resolution = r.integer("resolution", *GRID_RESOLUTIONS)
            nodes, what = resolution * resolution, f"grid nodes ({resolution} x {resolution})"
        rng = r.numbers(mat, "range", n, "materials range")
        if np.any(rng == 0):
            raise r.fail("info.json's materials range holds a zero")
        size = (n + 1) * nodes * 3
        if doc.get("basis") is not None:
            v = doc["basis"]
            if not isinstance(v, list) or len(v) != size:
                got = f"{len(v)} values" if isinstance(v, list) else _shown(v)
                raise r.fail(f"info.json's 'basis' is {got}; {n + 1} planes x {nodes} {what} x 3 is {size}")
            b = r._finite(v, "'basis'")
            if b.min() < 0 or b.max() > 255:
                raise r.fail("info.json's 'basis' holds values outside 0..255")
            basis = np.round(b).astype(np.uint8).reshape(n + 1, nodes, 3)
        elif (folder / MATERIALS_BIN).is_file():
            got = (folder / MATERIALS_BIN).stat().st_size
            if got != size:
                raise r.fail(
                    f"materials.bin holds {got} bytes; {n + 1} planes x {nodes} {what} x 3 is {size} "
                    "(several materials are not read)"
                )
            basis = np.fromfile(folder / MATERIALS_BIN, np.uint8).reshape(n + 1, nodes, 3)
        else:
            article = "an" if kind == "rbf" else "a"
            raise r.fail(f"{article} {kind} with no basis: no 'basis' in info.json and no materials.bin")
    quality = doc.get("quality")
    # only a JPEG quality (1..100) is kept; anything else (1e400 reads as inf) is ignored: not needed to read
    number = isinstance(quality, (int, float)) and not isinstance(quality, bool)
    quality = int(quality) if number and math.isfinite(quality) and 1 <= quality <= 100 else None
    profile = doc.get("colorprofile")
    profile = profile if isinstance(profile, str) else None
    extra = {k: doc[k] for k in ("pixelSizeInMM",) if k in doc}
    images, count = [], (n + 2) // 3
    try:
        # every header or tile index checked before the planes are allocated; then one image at a time
        if layout == "image":
            for j in range(count):
                images.append(_plane_header(folder / f"plane_{j}.jpg", w, h))  # closed below, should one fail
        else:
            sources = tiles.plane_sources(folder, layout, count, w, h)
        planes = np.empty((h, w, n), np.uint8)
        for j in range(count):
            path = folder / f"plane_{j}.jpg"
            rgb = _decode(images[j], path) if layout == "image" else tiles.assemble(sources[j])
            if rgb.shape != (h, w, 3):
                raise ModelFileError(f"{path}: decodes to {rgb.shape}, not {h}x{w} RGB")
            k = min(3, n - 3 * j)
            planes[..., 3 * j : 3 * j + k] = rgb[..., :k]
    finally:
        for im in images:
            im.close()
    return RelightFile(
        kind, space, planes, scale, bias, lights, sigma, rng, basis, quality, profile, extra, layout, resolution
    )
