"""The HSH ``.rti`` file format (RTIBuilder's default output, shown by RTIViewer): read, write, quantise.

The layout, from the Universal RTI Format draft (Corsini, Gunawardane, ISTI-CNR 2008) as RTIViewer 1.1
(``universalrti.cpp``, ``hsh.cpp``), relight (``src/legacy_rti.cpp``) and joncooper/rti (``js/rti.coffee``)
read it, and as RTIBuilder's own files (``#HSH1.2`` with CR LF line ends) have it::

    #HSH1.2                      comment lines, each starting with '#'; written: this one
    3                            RTI type: 0 reserved, 1 PTM, 2 SH, 3 HSH, 4 adaptive (only 3 is read)
    W H 3                        width, height, colour bands: exactly three integers
    T 2 1                        terms (4, 9 or 16), basis type (2 = RGB, 1 = LRGB), element size (bytes)
    <T float32 scales> <T float32 biases>         little endian, right after the line end
    <W*H*3*T coefficient bytes>                   rows top first, x left to right; per pixel the bands
                                                  R, G, B, per band its T terms
    [<?xpacket ... XMP metadata>]                 optional, after the coefficients (draft, 2.3)

A coefficient is ``byte / 255 * scale[t] + bias[t]`` (all readers; the draft's ``byte * scale + bias``
is not what any of them do).  Lines end with LF or CR LF and are written with CR LF, as the draft
asks; RTIViewer needs exactly three space-separated numbers on the two size lines.  Only what every
reader handles is read or written: 3 bands, basis type 2 (RGB), one byte per element.  A terms count
of 1 or 2 is read as 4 or 9, as RTIViewer does.  RTIViewer 1.1 holds at most 9 terms; 16-term files
are read by joncooper/rti's viewer.

Quantisation (:func:`quantise`): per term, over all pixels and bands, the float32 ``bias`` is the
least value (rounded down to float32) and the float32 ``scale`` the span above it (rounded up), so
every value lies in [bias, bias + scale] and its nearest byte is within ``scale / 255 / 2`` of it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cbm.fitting.core.atomic import atomic_output
from cbm.fitting.core.errors import CbmError

RTI_SUFFIX = ".rti"
RTI_TYPE_HSH = 3
RTI_TYPES = {0: "reserved", 1: "PTM", 2: "SH", 3: "HSH", 4: "adaptive basis"}
BASIS_RGB = 2
BASIS_TYPES = {1: "LRGB", 2: "RGB"}
ELEMENT_SIZE = 1
BANDS = 3
HSH_TERMS = (4, 9, 16)
#: terms counts that RTIViewer reads as the number of terms of an order (universalrti.cpp)
_LEGACY_TERMS = {1: 4, 2: 9}
WRITE_COMMENT = "HSH1.2"
XMP_SIGNATURE = b"<?xpacket"
#: longest header line (type, sizes) and comment line read
_MAX_LINE = 256
_MAX_COMMENT = 4096


# --------------------------------------------------------------------------------------------------
# the file


@dataclass(frozen=True)
class RTIFile:
    """One HSH .rti file's content, rows top first (as in the file and every image in memory here).

    coef_bytes : (H, W, 3, T) uint8 (band R, G, B; term);  scale, bias : (T,) float32;
    basis_type : 2 (RGB);  metadata : the XMP packet after the coefficients, b"" if none.
    """

    coef_bytes: np.ndarray
    scale: np.ndarray
    bias: np.ndarray
    basis_type: int = BASIS_RGB
    metadata: bytes = b""

    @property
    def shape(self) -> tuple[int, int]:
        return self.coef_bytes.shape[0], self.coef_bytes.shape[1]

    @property
    def terms(self) -> int:
        return self.coef_bytes.shape[3]

    @property
    def coeffs(self) -> np.ndarray:
        """The coefficients ``byte / 255 * scale + bias`` (computed in double, as RTIViewer does),
        float32, shaped as :attr:`coef_bytes`."""
        scale = np.asarray(self.scale, np.float64)
        bias = np.asarray(self.bias, np.float64)
        return (self.coef_bytes / 255.0 * scale + bias).astype(np.float32)


def _check(rti: RTIFile) -> None:
    c = rti.coef_bytes
    if not isinstance(c, np.ndarray) or c.dtype != np.uint8 or c.ndim != 4:
        raise ValueError("RTIFile.coef_bytes must be an (H, W, 3, terms) uint8 array")
    h, w, bands, terms = c.shape
    if h == 0 or w == 0 or bands != BANDS or terms not in HSH_TERMS:
        raise ValueError(f"RTIFile.coef_bytes is {c.shape}: an HSH .rti holds (H, W, 3, 4|9|16) bytes")
    for name in ("scale", "bias"):
        v = np.asarray(getattr(rti, name))
        if v.shape != (terms,) or not np.all(np.isfinite(v)):
            raise ValueError(f"RTIFile.{name} must be {terms} finite numbers, got {v!r}")
    if rti.basis_type != BASIS_RGB:
        raise ValueError(f"only basis type {BASIS_RGB} (RGB) is written, not {rti.basis_type}")
    if rti.metadata and not rti.metadata.startswith(XMP_SIGNATURE):
        raise ValueError("RTIFile.metadata must be an XMP packet (starting with <?xpacket)")


def write_rti(path: str | Path, rti: RTIFile) -> None:
    """Write ``rti`` as an HSH .rti file (header lines ending CR LF), atomically."""
    _check(rti)
    h, w, bands, terms = rti.coef_bytes.shape
    lines = [f"#{WRITE_COMMENT}", str(RTI_TYPE_HSH), f"{w} {h} {bands}", f"{terms} {rti.basis_type} {ELEMENT_SIZE}"]
    header = ("\r\n".join(lines) + "\r\n").encode("ascii")
    with atomic_output(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(header)
            f.write(np.asarray(rti.scale, "<f4").tobytes())
            f.write(np.asarray(rti.bias, "<f4").tobytes())
            f.write(np.ascontiguousarray(rti.coef_bytes).tobytes())
            f.write(rti.metadata)


class _Reader:
    """Reads an .rti header from bytes, line by line."""

    def __init__(self, data: bytes, path: Path):
        self.data, self.path, self.pos = data, path, 0

    def fail(self, what: str) -> CbmError:
        return CbmError(f"{self.path}: {what}")

    def line(self, what: str, limit: int = _MAX_LINE) -> str:
        end = self.data.find(b"\n", self.pos, self.pos + limit)
        if end < 0:
            if len(self.data) - self.pos < limit:
                raise self.fail(f"the file ends before the {what} line; it is truncated, or not an .rti file")
            raise self.fail(f"the {what} line is longer than {limit} bytes; not an .rti file, or a damaged header")
        text = self.data[self.pos : end].rstrip(b"\r").decode("ascii", errors="replace")
        self.pos = end + 1
        return text

    def integers(self, what: str, names: tuple[str, ...]) -> list[int]:
        text = self.line(what)
        parts = text.split()
        shown = text if len(text) <= 40 else text[:40] + "..."
        if len(parts) != len(names):
            raise self.fail(
                f"the {what} line is {shown!r}: expected {len(names)} whole number{'s' * (len(names) > 1)} "
                f"({', '.join(names)}); the header is damaged"
            )
        values = []
        for name, part in zip(names, parts):
            try:
                values.append(int(part))
            except ValueError:
                raise self.fail(f"{name} is {part[:20]!r}, not a whole number; the header is damaged") from None
        return values


def read_rti(path: str | Path) -> RTIFile:
    """Read an HSH .rti file (RTI type 3, 3 bands, RGB basis, byte coefficients).

    Raises :class:`CbmError` naming the file and the fault for anything else: another RTI type or
    layout, a damaged header, a truncated payload or bytes after it that are not XMP metadata.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise CbmError(f"{path}: file not found") from None
    except IsADirectoryError:
        raise CbmError(f"{path}: is a folder, not an .rti file") from None
    except OSError as exc:
        raise CbmError(f"{path}: cannot read ({exc.strerror})") from None
    r = _Reader(data, path)
    while data.startswith(b"#", r.pos):
        r.line("comment", _MAX_COMMENT)
    first = r.line("RTI type")
    try:
        rti_type = int(first)
    except ValueError:
        shown = first if len(first) <= 20 else first[:20] + "..."
        raise r.fail(f"not an .rti file (the line after the comments is {shown!r}, expected the RTI type 3)") from None
    if rti_type != RTI_TYPE_HSH:
        kind = RTI_TYPES.get(rti_type, "unknown")
        raise r.fail(f"RTI type {rti_type} ({kind}) is not supported; this reads HSH .rti files (type 3)")
    w, h, bands = r.integers("size", ("width", "height", "bands"))
    if w <= 0 or h <= 0:
        raise r.fail(f"size {w}x{h}: width and height must be positive; the header is damaged")
    if bands != BANDS:
        raise r.fail(f"{bands} colour bands: only 3 (RGB) are supported, as in RTIViewer and relight")
    terms, basis_type, element_size = r.integers("basis", ("terms", "basis type", "element size"))
    terms = _LEGACY_TERMS.get(terms, terms)
    if terms not in HSH_TERMS:
        raise r.fail(f"{terms} terms: an HSH has 4, 9 or 16; the header is damaged")
    if basis_type != BASIS_RGB:
        kind = BASIS_TYPES.get(basis_type, "unknown")
        raise r.fail(f"basis type {basis_type} ({kind}) is not supported; this reads basis type 2 (RGB)")
    if element_size != ELEMENT_SIZE:
        raise r.fail(f"element size {element_size}: only 1-byte coefficients are supported")
    need = 8 * terms + w * h * bands * terms
    have = len(data) - r.pos
    if have < need:
        raise r.fail(
            f"{have} bytes after the header, but a {w}x{h} HSH of {terms} terms holds {need} "
            f"(scales, biases, {bands * terms} bytes a pixel): the file is truncated"
        )
    scale = np.frombuffer(data, "<f4", terms, r.pos).astype(np.float32)
    bias = np.frombuffer(data, "<f4", terms, r.pos + 4 * terms).astype(np.float32)
    if not (np.all(np.isfinite(scale)) and np.all(np.isfinite(bias))):
        raise r.fail("the scales or biases hold NaN or infinite values; the file is damaged")
    start = r.pos + 8 * terms
    coef = np.frombuffer(data, np.uint8, w * h * bands * terms, start).reshape(h, w, bands, terms).copy()
    extra = data[r.pos + need :]
    if extra and not extra.startswith(XMP_SIGNATURE):
        raise r.fail(
            f"{len(extra)} bytes after the coefficients of a {w}x{h} HSH of {terms} terms, and not XMP "
            "metadata: the header's size is wrong, or the file is damaged"
        )
    return RTIFile(coef, scale, bias, basis_type, bytes(extra))


# --------------------------------------------------------------------------------------------------
# quantisation


def _float32_down(x: np.ndarray) -> np.ndarray:
    f = x.astype(np.float32)
    return np.where(f.astype(np.float64) > x, np.nextafter(f, np.float32(-np.inf)), f)


def _float32_up(x: np.ndarray) -> np.ndarray:
    f = x.astype(np.float32)
    return np.where(f.astype(np.float64) < x, np.nextafter(f, np.float32(np.inf)), f)


def quantise(values: np.ndarray, grid: tuple[np.ndarray, np.ndarray] | None = None) -> RTIFile:
    """Quantise (H, W, 3, T) HSH coefficients to an :class:`RTIFile`, per term over all pixels and bands::

        bias  = min, rounded down to float32
        scale = max - bias, rounded up to float32     (0 for a term that is one float32 value)
        byte  = round((a - bias) / scale * 255)        so |a - (byte / 255 * scale + bias)| <= scale / 255 / 2

    (the bound in double arithmetic, as RTIViewer dequantises; :attr:`RTIFile.coeffs`, float32, adds
    float32 rounding).  ``grid`` = (scale, bias) of the file the coefficients came from is kept when
    every value lies on it (within 1e-3 of a byte), so an imported .rti is written back byte for byte.
    """
    a = np.asarray(values, np.float64)
    if a.ndim != 4 or a.shape[2] != BANDS or a.shape[3] not in HSH_TERMS or a.shape[0] == 0 or a.shape[1] == 0:
        raise ValueError(f"HSH coefficients must be (H, W, 3, 4|9|16), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise CbmError("the HSH coefficients hold NaN or infinite values; the model is damaged, refit it")
    terms = a.shape[3]
    flat = a.reshape(-1, terms)
    if grid is not None:
        scale, bias = (np.asarray(g, np.float32).reshape(-1) for g in grid)
        if scale.shape == bias.shape == (terms,) and np.all(scale > 0):
            pos = (flat - bias.astype(np.float64)) / scale.astype(np.float64) * 255.0
            if np.all(np.abs(pos - np.round(pos)) < 1e-3) and pos.min() > -0.5 and pos.max() < 255.5:
                q = np.clip(np.round(pos), 0, 255).astype(np.uint8)
                return RTIFile(q.reshape(a.shape), scale, bias)
    lo, hi = flat.min(axis=0), flat.max(axis=0)
    bias = _float32_down(lo)
    scale = _float32_up(hi - bias.astype(np.float64))
    s64 = scale.astype(np.float64)
    pos = (flat - bias.astype(np.float64)) / np.where(s64 > 0, s64, 1.0) * 255.0
    q = np.clip(np.round(pos), 0, 255).astype(np.uint8)
    return RTIFile(q.reshape(a.shape), scale, bias)
