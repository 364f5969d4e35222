"""JPEG-compressed .ptm files, PTM_FORMAT_JPEG_LRGB and PTM_FORMAT_JPEG_RGB: read and write.

The layout (HP Labs "PTM file format 1.2"; the facts cross-checked against three open readers:
cceh/rti ``rti-builder/ptmlib.c``, RTIViewer's ``rtiviewer/src/ptm.cpp`` and ``ptm.h``
(``JPEGLRGBPtm``) and jpview's ``JPEGLRGBReader.java``)::

    PTM_1.2
    PTM_FORMAT_JPEG_LRGB         or PTM_FORMAT_JPEG_RGB
    W H
    s0 .. s5                     6 scales  } as in the raw formats (:mod:`cbm.fitting.formats.ptm.ptmfile`)
    b0 .. b5                     6 biases  }
    q                            compression parameter: the JPEG quality it was written at
    t_0 .. t_{n-1}               transform per plane: 0 none, 1 inverted reference, 2 motion compensation
    x_0 .. x_{n-1}               motion vector per plane, x   } used by transform 2 only
    y_0 .. y_{n-1}               motion vector per plane, y   }
    o_0 .. o_{n-1}               order: plane k is rebuilt o_k-th (a permutation of 0..n-1)
    r_0 .. r_{n-1}               reference plane of each plane, -1 for none
    c_0 .. c_{n-1}               byte size of each plane's JPEG stream
    e_0 .. e_{n-1}               byte size of each plane's side information
    <payload>                    after the line end that follows e_{n-1}: for k = 0..n-1,
                                 c_k bytes of plane k's JPEG, then e_k bytes of its side information

Numbers are read as tokens, like the rest of the header.  n = 9 planes for LRGB (a0..a5, then
R, G, B) and 18 for RGB (a0..a5 of red, of green, of blue).  Each JPEG is one grayscale image
of W x H bytes, rows bottom to top like the raw payloads (its first row is the picture's bottom:
RTIViewer and jpview flip each decoded plane vertically, ptmlib copies it into its bottom-up
blocks as it is).  The planes are rebuilt in the order o, each from its decoded JPEG ``d``::

    plane_k = d                                   r_k = -1 (an intra plane)
    plane_k = (ref + d - 128) mod 256             ref = plane r_k, or 255 - plane r_k for t_k = 1

(RTIViewer and jpview add 256 to a negative sum and leave one above 255 as it is; ptmlib, in
bytes, wraps both ways; the bytes here wrap both ways.)  The reference is plane r_k as rebuilt
and corrected, so it must come earlier in the order.  Then the side information corrects
single pixels: records of 5 bytes, a 4-byte big-endian pixel index ``row * W + x`` in the JPEG's
own row order, then the byte that pixel holds.

Refused, each with a line that says so: motion compensation with a vector other than (0, 0)
(no open reader implements it, and its sign and border rules are not known), any other
transform, and anything that does not add up: an order that is not a permutation, a reference
to itself or to a plane rebuilt later, stream sizes that do not sum to the file's length, a
stream that is not a grayscale W x H JPEG.  Sizes are checked against the file's length before
anything is allocated from them.
"""

from __future__ import annotations

import io
import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cbm.fitting.core.atomic import atomic_output
from cbm.fitting.formats.ptm.ptm_header import (
    FORMAT_JPEG_LRGB,
    FORMAT_JPEG_RGB,
    FORMAT_LRGB,
    JPEG_FORMATS,
    N_COEFFS,
    HeaderReader,
    PTMFile,
    header_lines,
)

#: coefficient planes of each JPEG format
N_PLANES = {FORMAT_JPEG_LRGB: 9, FORMAT_JPEG_RGB: 18}
TRANSFORM_NONE, TRANSFORM_INVERT, TRANSFORM_MOTION = 0, 1, 2
SIDE_RECORD = 5
#: a JPEG stream holds at least this many bits per 8x8 block (baseline Huffman needs 2: a DC code
#: and an end of block); a stream too short for its image is refused before it is decoded
MIN_BITS_PER_BLOCK = 1
DEFAULT_QUALITY = 90


def plane_names(fmt: str) -> list[str]:
    """The planes of a JPEG format in file order: a0..a5, red, green, blue for LRGB; red a0 ..
    blue a5 for RGB."""
    coeffs = [f"a{i}" for i in range(N_COEFFS)]
    if fmt == FORMAT_JPEG_LRGB:
        return [*coeffs, "red", "green", "blue"]
    return [f"{c} {a}" for c in ("red", "green", "blue") for a in coeffs]


@dataclass(frozen=True)
class Scheme:
    """The compression lines of a JPEG .ptm header, one entry per plane (see the module docstring)."""

    quality: int
    transforms: tuple[int, ...]
    motion_x: tuple[int, ...]
    motion_y: tuple[int, ...]
    order: tuple[int, ...]
    references: tuple[int, ...]

    def ranked(self) -> list[int]:
        """The planes in the order they are rebuilt."""
        return sorted(range(len(self.order)), key=self.order.__getitem__)


def check_scheme(scheme: Scheme, names: Sequence[str], fail: Callable[[str], Exception]) -> None:
    """Raise ``fail(why)`` unless ``scheme`` can be rebuilt: order a permutation, every reference
    an earlier plane, every transform one this module applies."""
    n = len(names)
    if sorted(scheme.order) != list(range(n)):
        raise fail(f"the plane order {list(scheme.order)} is not a permutation of 0..{n - 1}; the header is damaged")
    for k, name in enumerate(names):
        ref = scheme.references[k]
        if ref < 0:
            if ref != -1:
                raise fail(f"plane {name} has reference plane {ref} (-1 or 0..{n - 1}); the header is damaged")
            continue
        if ref >= n or ref == k:
            what = "itself" if ref == k else f"plane {ref}, of planes 0..{n - 1}"
            raise fail(f"plane {name} is predicted from {what}; the header is damaged")
        if scheme.order[ref] > scheme.order[k]:
            raise fail(
                f"plane {name} is predicted from plane {names[ref]}, which the order rebuilds after it; "
                "the header is damaged"
            )
        t, mv = scheme.transforms[k], (scheme.motion_x[k], scheme.motion_y[k])
        if t == TRANSFORM_MOTION and mv != (0, 0):
            raise fail(
                f"plane {name} is predicted with motion compensation (motion vector {mv[0]}, {mv[1]}), "
                "which is not supported (only motion vector 0, 0 is: plain prediction)"
            )
        if t not in (TRANSFORM_NONE, TRANSFORM_INVERT, TRANSFORM_MOTION):
            raise fail(
                f"plane {name} has transform {t} (0 none, 1 inverted reference, 2 motion compensation); "
                "the header is damaged or of a newer kind"
            )


# --------------------------------------------------------------------------------------------------
# reading


def read_jpeg_body(
    r: HeaderReader, fmt: str, w: int, h: int, scale: np.ndarray, bias: np.ndarray, version: str
) -> PTMFile:
    """The rest of a JPEG .ptm after its biases (``r`` positioned there): the compression lines,
    then the planes, rebuilt into the :class:`PTMFile` of the raw format."""
    names = plane_names(fmt)
    n = len(names)

    def ints(what: str, count: int) -> tuple[int, ...]:
        return tuple(int(r.number(f"{fmt} {what}" + (f" {i}" if count > 1 else ""), int)) for i in range(count))

    quality = ints("compression parameter", 1)[0]
    transforms, motion_x, motion_y = ints("transform", n), ints("motion vector x", n), ints("motion vector y", n)
    order, references = ints("order", n), ints("reference plane", n)
    sizes, side_sizes = ints("JPEG size", n), ints("side information size", n)
    r.end_of_header(f"{n} side information sizes")
    scheme = Scheme(quality, transforms, motion_x, motion_y, order, references)
    check_scheme(scheme, names, r.fail)

    for name, c, e in zip(names, sizes, side_sizes):
        if c <= 0 or e < 0:
            raise r.fail(f"plane {name} has JPEG size {c} and side information size {e}; the header is damaged")
        if e % SIDE_RECORD:
            raise r.fail(
                f"plane {name} has {e} bytes of side information, not a whole number of "
                f"{SIDE_RECORD}-byte records; the header is damaged"
            )
    need, have = sum(sizes) + sum(side_sizes), len(r.data) - r.pos
    if have != need:
        what = "truncated" if have < need else f"{have - need} bytes too long"
        raise r.fail(f"{have} bytes of JPEG planes, but the header's sizes add up to {need}: the file is {what}")
    blocks = math.ceil(w / 8) * math.ceil(h / 8)
    for name, c in zip(names, sizes):
        if c * 8 < blocks * MIN_BITS_PER_BLOCK:
            raise r.fail(
                f"plane {name}'s JPEG stream is {c} bytes, too short for a {w}x{h} image; the header's size is damaged"
            )

    streams, sides, pos = [], [], r.pos
    for c, e in zip(sizes, side_sizes):
        streams.append(r.data[pos : pos + c])
        sides.append(r.data[pos + c : pos + c + e])
        pos += c + e
    planes: list[np.ndarray | None] = [None] * n
    for k in scheme.ranked():
        d = decode_plane(streams[k], w, h, lambda why, k=k: r.fail(f"plane {names[k]}: {why}"))
        ref = references[k]
        if ref >= 0:
            base = planes[ref] if transforms[k] != TRANSFORM_INVERT else 255 - planes[ref]
            d = predicted(base, d)
        apply_side_information(d, sides[k], lambda why, k=k: r.fail(f"plane {names[k]}'s side information {why}"))
        planes[k] = d
    return _ptm_file(fmt, planes, w, h, scale, bias, version)


def predicted(base: np.ndarray, decoded: np.ndarray) -> np.ndarray:
    """``(base + decoded - 128) mod 256`` as uint8."""
    return ((base.astype(np.int16) + decoded.astype(np.int16) - 128) & 0xFF).astype(np.uint8)


def residual(plane: np.ndarray, base: np.ndarray) -> np.ndarray:
    """What a predicted plane stores: ``(plane - base + 128) mod 256``, the inverse of :func:`predicted`."""
    return ((plane.astype(np.int16) - base.astype(np.int16) + 128) & 0xFF).astype(np.uint8)


def decode_plane(stream: bytes, w: int, h: int, fail: Callable[[str], Exception]) -> np.ndarray:
    """One grayscale JPEG stream as (h, w) uint8, rows as stored; its header is checked before
    the image is decoded."""
    from PIL import Image, UnidentifiedImageError

    def unreadable(exc: Exception) -> Exception:
        why = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        return fail(f"not a readable JPEG ({why[:80]}); the file is damaged")

    errors = (OSError, ValueError, SyntaxError, EOFError, Image.DecompressionBombError)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", Image.DecompressionBombWarning)
        try:
            img = Image.open(io.BytesIO(stream), formats=["JPEG"])
        except UnidentifiedImageError:
            raise fail("not a JPEG stream; the file is damaged") from None
        except errors as exc:
            raise unreadable(exc) from None
        if img.size != (w, h):
            raise fail(f"the JPEG is {img.size[0]}x{img.size[1]}, the PTM {w}x{h}; the file is damaged")
        if img.mode != "L":
            raise fail(
                f"the JPEG has {len(img.getbands())} channels ({img.mode}), a PTM plane one; the file is damaged"
            )
        try:
            img.load()
        except errors as exc:
            raise unreadable(exc) from None
    return np.array(img, np.uint8)


def apply_side_information(plane: np.ndarray, side: bytes, fail: Callable[[str], Exception]) -> None:
    """Set the pixels that ``side`` (5-byte records: big-endian index, byte) names, in place."""
    if not side:
        return
    rec = np.frombuffer(side, np.uint8).reshape(-1, SIDE_RECORD).astype(np.int64)
    index = (rec[:, 0] << 24) | (rec[:, 1] << 16) | (rec[:, 2] << 8) | rec[:, 3]
    if index.max() >= plane.size:
        raise fail(f"names pixel {int(index.max())} of a {plane.shape[1]}x{plane.shape[0]} image; the file is damaged")
    plane.reshape(-1)[index] = rec[:, 4].astype(np.uint8)


def _ptm_file(
    fmt: str, planes: list[np.ndarray], w: int, h: int, scale: np.ndarray, bias: np.ndarray, version: str
) -> PTMFile:
    """Planes in file order, rows bottom to top, as the raw format's PTMFile (rows top first)."""
    stack = np.stack(planes)[:, ::-1]  # (n, h, w), top row first
    if fmt == FORMAT_JPEG_LRGB:
        coef = stack[:N_COEFFS].transpose(1, 2, 0)
        rgb = np.ascontiguousarray(stack[N_COEFFS:].transpose(1, 2, 0))
    else:
        coef = stack.reshape(3, N_COEFFS, h, w).transpose(2, 3, 0, 1)
        rgb = None
    return PTMFile(JPEG_FORMATS[fmt], np.ascontiguousarray(coef), scale, bias, rgb, version, fmt)


# --------------------------------------------------------------------------------------------------
# writing


def file_planes(ptm: PTMFile) -> list[np.ndarray]:
    """``ptm``'s byte planes in the JPEG format's file order, rows bottom to top."""
    if ptm.format == FORMAT_LRGB:
        planes = [ptm.coef_bytes[..., i] for i in range(N_COEFFS)] + [ptm.rgb[..., c] for c in range(3)]
    else:
        planes = [ptm.coef_bytes[:, :, c, i] for c in range(3) for i in range(N_COEFFS)]
    return [np.ascontiguousarray(p[::-1], np.uint8) for p in planes]


def encode_plane(plane: np.ndarray, quality: int) -> bytes:
    """One (h, w) uint8 plane as a grayscale baseline JPEG (Pillow, no chroma: one component)."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(plane, "L").save(buf, "JPEG", quality=quality)
    return buf.getvalue()


def write_ptm_jpeg(
    path: str | Path,
    ptm: PTMFile,
    quality: int = DEFAULT_QUALITY,
    references: Sequence[int] | None = None,
    inverted: Sequence[bool] | None = None,
    order: Sequence[int] | None = None,
    correct_above: int | None = 64,
) -> None:
    """Write ``ptm`` as PTM_FORMAT_JPEG_LRGB (an LRGB ptm) or PTM_FORMAT_JPEG_RGB, atomically.

    quality : Pillow's JPEG quality 1..100 (the header's compression parameter).
    references : per plane in file order (:func:`plane_names`), the plane it is predicted from
        or -1; default all -1 (every plane its own JPEG, as cceh/rti's writer does).
    inverted : per plane, predict from 255 - the reference (transform 1); default none.
    order : per plane, its rank in the rebuilding; default planes in file order, each after
        its reference.
    correct_above : pixels that the reader would rebuild more than this many bytes off get
        side information (wrapped predictions, JPEG ringing at edges); None writes none.

    Prediction is closed-loop: each residual is taken against the reference as the reader
    rebuilds it.  The result reads back with :func:`cbm.fitting.formats.ptm.ptmfile.read_ptm`.
    """
    if not 1 <= quality <= 100:
        raise ValueError(f"JPEG quality {quality} is not in 1..100")
    fmt = FORMAT_JPEG_LRGB if ptm.format == FORMAT_LRGB else FORMAT_JPEG_RGB
    names = plane_names(fmt)
    n = len(names)
    refs = tuple(int(v) for v in references) if references is not None else (-1,) * n
    inv = tuple(bool(v) for v in inverted) if inverted is not None else (False,) * n
    if len(refs) != n or len(inv) != n or (order is not None and len(order) != n):
        raise ValueError(f"{fmt} has {n} planes: references, inverted and order need one entry each")
    ranks = tuple(int(v) for v in order) if order is not None else _default_order(refs)
    transforms = tuple(TRANSFORM_INVERT if i and r >= 0 else TRANSFORM_NONE for i, r in zip(inv, refs))
    scheme = Scheme(quality, transforms, (0,) * n, (0,) * n, ranks, refs)
    check_scheme(scheme, names, ValueError)

    planes = file_planes(ptm)
    h, w = planes[0].shape
    rebuilt: list[np.ndarray | None] = [None] * n
    streams, sides = [b""] * n, [b""] * n
    for k in scheme.ranked():
        want = planes[k]
        base = None
        if refs[k] >= 0:
            base = rebuilt[refs[k]] if not inv[k] else 255 - rebuilt[refs[k]]
        streams[k] = encode_plane(want if base is None else residual(want, base), quality)
        got = decode_plane(streams[k], w, h, ValueError)
        if base is not None:
            got = predicted(base, got)
        if correct_above is not None:
            bad = np.flatnonzero(np.abs(got.astype(np.int16) - want) > correct_above)
            rec = np.empty((bad.size, SIDE_RECORD), np.uint8)
            rec[:, :4] = bad.astype(">u4").view(np.uint8).reshape(-1, 4)
            rec[:, 4] = want.reshape(-1)[bad]
            sides[k] = rec.tobytes()
            got.reshape(-1)[bad] = want.reshape(-1)[bad]
        rebuilt[k] = got

    def line(values: Sequence[int]) -> str:
        return " ".join(str(int(v)) for v in values)

    header = [
        *header_lines(ptm, fmt),
        str(quality),
        line(transforms),
        line(scheme.motion_x),
        line(scheme.motion_y),
        line(ranks),
        line(refs),
        line(len(s) for s in streams),
        line(len(s) for s in sides),
        "",
    ]
    with atomic_output(path) as tmp:
        with open(tmp, "wb") as f:
            f.write("\n".join(header).encode("ascii"))
            for stream, side in zip(streams, sides):
                f.write(stream)
                f.write(side)


def _default_order(refs: Sequence[int]) -> tuple[int, ...]:
    """Ranks that rebuild the planes in file order, each after its reference chain."""
    ranks: dict[int, int] = {}

    def visit(k: int, seen: tuple[int, ...]) -> None:
        if k in ranks:
            return
        if k in seen:
            raise ValueError(f"the references {list(refs)} go round in a circle through plane {k}")
        if 0 <= refs[k] < len(refs):
            visit(refs[k], (*seen, k))
        ranks[k] = len(ranks)

    for k in range(len(refs)):
        visit(k, ())
    return tuple(ranks[k] for k in range(len(refs)))
