"""Images in and out: 8/16-bit rasters (PNG, JPEG, TIFF) and float EXR images.

Rasters keep their stored integer type (uint8 or uint16) so that a large capture is decoded to float
only tile by tile.  Every writer goes through :func:`cbm.fitting.core.atomic.atomic_output`: a
failure never leaves a half-written file under the final name.
"""

from __future__ import annotations

import io
import os
import warnings
from pathlib import Path

import numpy as np

from cbm.fitting.core.atomic import atomic_output
from cbm.fitting.core.errors import CbmError

RASTER_SUFFIXES = {".png", ".jpg", ".jpeg", ".tif", ".tiff"}
EXR_SUFFIX = ".exr"
#: most pixels of one image read: 2^28 (16384 x 16384) is 1.5 GB as 16-bit RGB; a header that
#: declares more is refused before anything is decoded (a decompression bomb, or a damaged header).
#: Pillow's own bomb limit (2 x ``PIL.Image.MAX_IMAGE_PIXELS``, 179 million by default: a 150 MP
#: back passes) applies where it is lower: :func:`pixel_limit`
MAX_PIXELS = 1 << 28


def pixel_limit() -> int:
    """The most pixels an image header may declare: :data:`MAX_PIXELS`, or Pillow's bomb limit if lower."""
    from PIL import Image

    return MAX_PIXELS if Image.MAX_IMAGE_PIXELS is None else min(MAX_PIXELS, 2 * int(Image.MAX_IMAGE_PIXELS))


#: largest magnitude of a usable EXR photo sample: beyond it (3e38 is a finite float32) squares and
#: sums overflow, so such samples are unusable, as non-finite ones are (masked out of every fit)
MAX_SAMPLE = 1e30


def _is_file(path: Path) -> bool:
    try:
        return path.is_file()
    except OSError as exc:  # a name too long, a parent that is not readable ...
        from cbm.fitting.core.atomic import os_error_text

        raise CbmError(os_error_text(exc, path)) from None


def image_size(path: str | os.PathLike) -> tuple[int, int] | None:
    """(width, height) that a PNG, JPEG, TIFF or EXR header declares, read without decoding its
    pixels (Pillow, OpenEXR's header_only); None for a header Pillow does not know (the decoder then
    says what is wrong).  Raises :class:`CbmError` naming the file for more than :data:`MAX_PIXELS`."""
    from PIL import Image

    path = Path(path)
    most = pixel_limit()
    limit = f"{most:,} pixels (about {int(most**0.5)}x{int(most**0.5)})"
    if path.suffix.lower() == EXR_SUFFIX:
        w, h = _exr_size(path)
        if w * h > most:
            raise CbmError(f"{path}: its header declares {w}x{h} pixels, more than {limit}; not read")
        return w, h
    if path.suffix.lower() not in RASTER_SUFFIXES:
        return None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter(
                "ignore"
            )  # DecompressionBombWarning, "Tag data larger than file" ...: refused or decoded below
            with Image.open(path) as im:
                w, h = im.size
    except Image.DecompressionBombError:
        raise CbmError(
            f"{path}: its header declares more than {limit}; a damaged file or a decompression bomb, not read"
        ) from None
    except OSError as exc:
        if exc.errno is not None:
            from cbm.fitting.core.atomic import os_error_text

            raise CbmError(os_error_text(exc, path)) from None
        return None  # Pillow does not know this header: the decoder says what is wrong
    except Exception:  # noqa: BLE001 - a damaged header: the decoder says what is wrong
        return None
    if w * h > most:
        raise CbmError(
            f"{path}: its header declares {w}x{h} pixels, more than {limit}; a damaged file or a decompression "
            "bomb, not read"
        )
    return int(w), int(h)


def _exr_size(path: Path) -> tuple[int, int]:
    """(width, height) of an EXR's data window, from its header alone."""
    import OpenEXR

    try:
        with OpenEXR.File(str(path), header_only=True) as f:
            lo, hi = f.header()["dataWindow"]
        return int(hi[0]) - int(lo[0]) + 1, int(hi[1]) - int(lo[1]) + 1
    except Exception as exc:  # noqa: BLE001 - OpenEXR raises bare RuntimeErrors for corrupt files
        raise CbmError(f"{path}: not a readable OpenEXR file ({exc})") from None


def undecodable(path: Path) -> CbmError:
    """The error of a photo whose pixels do not decode (cut short, not what its name says)."""
    return CbmError(f"{path}: cannot decode this image; is the file complete and a real {path.suffix[1:].upper()}?")


def read_image(path: str | os.PathLike) -> np.ndarray:
    """Read an image as (H, W, 3) in its stored type: uint8/uint16 rasters, float32 EXR.

    Grey images are repeated to three channels; an alpha channel is dropped.
    Raises :class:`CbmError` naming the file when it is missing or cannot be decoded.
    """
    path = Path(path)
    if not _is_file(path):
        raise CbmError(f"{path}: image not found; check the path in the capture file")
    suffix = path.suffix.lower()
    if suffix == EXR_SUFFIX:
        image_size(path)  # refuses a header declaring too many pixels before anything is decoded
        img = read_exr_rgb(path)
        with np.errstate(invalid="ignore"):
            img[np.abs(img) > MAX_SAMPLE] = np.inf  # absurd samples are unusable, as non-finite ones
    elif suffix in RASTER_SUFFIXES:
        import cv2  # OpenCV keeps 16-bit PNG/TIFF at full depth (Pillow does not)

        image_size(path)  # refuses a header declaring too many pixels before anything is decoded
        data = np.fromfile(path, dtype=np.uint8)
        try:
            img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
        except cv2.error:  # OpenCV's own pixel limit (2^30), or a header it cannot use
            raise CbmError(
                f"{path}: cannot decode this image (its header declares a size OpenCV refuses); is it a real "
                f"{suffix[1:].upper()}?"
            ) from None
        if img is None:
            raise undecodable(path)
        if img.dtype not in (np.uint8, np.uint16):
            raise CbmError(f"{path}: unsupported sample type {img.dtype}; save it as 8 or 16-bit, or EXR")
        if img.ndim == 3:
            img = img[:, :, 2::-1] if img.shape[2] >= 3 else img[:, :, :1]  # BGR(A) -> RGB
    else:
        raise CbmError(f"{path}: unsupported image type '{suffix}'; use PNG, JPEG, TIFF or EXR")
    if img.ndim == 2:
        img = img[:, :, None]
    if img.shape[2] == 1:
        img = np.repeat(img, 3, axis=2)
    return np.ascontiguousarray(img)


def write_png(path: str | os.PathLike, img: np.ndarray) -> None:
    """Write an (H, W, 3|4) uint8 or uint16 array as PNG, atomically."""
    import cv2

    if img.dtype not in (np.uint8, np.uint16):
        raise TypeError(f"write_png wants uint8 or uint16, got {img.dtype}")
    arr = img[:, :, ::-1] if img.ndim == 3 and img.shape[2] == 3 else img
    if img.ndim == 3 and img.shape[2] == 4:
        arr = img[:, :, [2, 1, 0, 3]]
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(arr))
    if not ok:
        raise CbmError(f"{path}: PNG encoding failed")
    with atomic_output(path) as tmp:
        buf.tofile(tmp)


def jpeg_bytes(rgb: np.ndarray, quality: int, ycc: bool) -> bytes:
    """An (h, w, 3) uint8 image as a baseline JPEG, 4:4:4, in YCbCr (``ycc``) or with its three
    channels coded apart, no gamma or profile; with optimised Huffman tables where they fit the
    output buffer Pillow gives them (the whole file must: 2 bytes a pixel at quality 95 and above,
    else 1, at least 64 KiB), else with the standard ones."""
    from PIL import Image, ImageFile

    im = Image.fromarray(np.ascontiguousarray(rgb), "RGB")

    def save(optimize: bool) -> bytes:
        buf = io.BytesIO()
        im.save(buf, "JPEG", quality=int(quality), subsampling=0, optimize=optimize, keep_rgb=not ycc)
        return buf.getvalue()

    plain = save(False)
    room = max(ImageFile.MAXBLOCK, (2 if quality >= 95 else 1) * im.size[0] * im.size[1])
    if len(plain) > 0.9 * room:  # optimised tables shrink it less than that
        return plain
    try:
        return save(True)
    except OSError:  # libjpeg's "Suspension not allowed here": the buffer was too small after all
        return plain


def write_exr_channels(
    path: str | os.PathLike, channels: dict[str, np.ndarray], attributes: dict[str, str] | None = None
) -> None:
    """Write named (H, W) float channels (float32 or float16) to one ZIP-compressed EXR, atomically."""
    import OpenEXR

    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    header.update(attributes or {})
    # OpenEXR.File replaces the dict's values with Channel objects: hand it a copy.
    data = {name: np.ascontiguousarray(arr) for name, arr in channels.items()}
    with atomic_output(path) as tmp:
        with OpenEXR.File(header, data) as f:
            f.write(str(tmp))


def read_exr_channels(path: str | os.PathLike) -> tuple[dict[str, np.ndarray], dict]:
    """Read every channel of an EXR as (H, W) arrays, and a copy of its header."""
    import OpenEXR

    path = Path(path)
    if not _is_file(path):
        raise CbmError(f"{path}: file not found")
    try:
        with OpenEXR.File(str(path), separate_channels=True) as f:
            header = dict(f.header())  # the header is empty once the file closes: copy it now
            channels = {name: np.array(ch.pixels) for name, ch in f.channels().items()}
    except CbmError:
        raise
    except Exception as exc:  # OpenEXR raises bare RuntimeErrors for corrupt files
        raise CbmError(f"{path}: not a readable OpenEXR file ({exc})") from None
    return channels, header


def read_exr_rgb(path: str | os.PathLike) -> np.ndarray:
    """Read an EXR image's R, G, B (or Y) channels as (H, W, 3) float32."""
    channels, _ = read_exr_channels(path)
    if all(c in channels for c in "RGB"):
        return np.stack([channels[c] for c in "RGB"], axis=-1).astype(np.float32)
    if "Y" in channels:
        return np.repeat(channels["Y"][:, :, None], 3, axis=2).astype(np.float32)
    raise CbmError(f"{path}: EXR has no R, G, B or Y channels (found {', '.join(sorted(channels))})")


def write_exr_rgb(path: str | os.PathLike, img: np.ndarray, half: bool = False) -> None:
    """Write an (H, W, 3) linear image as an RGB EXR (float16 when ``half``)."""
    dtype = np.float16 if half else np.float32
    write_exr_channels(path, {c: img[:, :, i].astype(dtype) for i, c in enumerate("RGB")})
