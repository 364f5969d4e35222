"""Images in and out: 8/16-bit rasters (PNG, JPEG, TIFF) and float EXR images.

Rasters keep their stored integer type (uint8 or uint16) so that a large capture is decoded to float
only tile by tile.  Every writer goes through :func:`cbm.fitting.io.atomic.atomic_output`: a
failure never leaves a half-written file under the final name.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from cbm.fitting.errors import CbmError
from cbm.fitting.io.atomic import atomic_output

RASTER_SUFFIXES = {".png", ".jpg", ".jpeg", ".tif", ".tiff"}
EXR_SUFFIX = ".exr"


def read_image(path: str | os.PathLike) -> np.ndarray:
    """Read an image as (H, W, 3) in its stored type: uint8/uint16 rasters, float32 EXR.

    Grey images are repeated to three channels; an alpha channel is dropped.
    Raises :class:`CbmError` naming the file when it is missing or cannot be decoded.
    """
    path = Path(path)
    if not path.is_file():
        raise CbmError(f"{path}: image not found; check the path in the capture file")
    suffix = path.suffix.lower()
    if suffix == EXR_SUFFIX:
        img = read_exr_rgb(path)
    elif suffix in RASTER_SUFFIXES:
        import cv2  # OpenCV keeps 16-bit PNG/TIFF at full depth (Pillow does not)

        data = np.fromfile(path, dtype=np.uint8)
        img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
        if img is None:
            raise CbmError(f"{path}: cannot decode this image; is the file complete and a real {suffix[1:].upper()}?")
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
    if not path.is_file():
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
