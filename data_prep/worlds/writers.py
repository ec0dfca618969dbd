"""Atomic, deterministic file writers and the image encodings of the three layouts.

Every file is first written to a hidden temporary name in its destination folder and then renamed with
``os.replace``, so an interrupted run never leaves a half-written file under its final name, and a
re-run over a complete tree simply replaces each file by an identical one.
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

PNG_COMPRESSION = 3  # cv2 default is 1; 3 is a good size/speed trade-off at these sizes


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> int:
    """Write ``data`` to ``path`` atomically (temp file in the same folder, then ``os.replace``).

    Args:
        path: destination file; its parent folders are created.
        data: the bytes to write.

    Returns:
        The number of bytes written.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise TypeError(f"atomic_write_bytes: expected bytes for {path}, got {type(data).__name__}")
    tmp = path.parent / f".{path.name}.{os.getpid()}.tmp"
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return len(data)


def atomic_write_text(path: str | os.PathLike, text: str) -> int:
    """Write UTF-8 ``text`` atomically; returns the number of bytes written."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def float_rgb_to_uint8(image: np.ndarray) -> np.ndarray:
    """Convert an RGB image in [0, 1] to uint8 (round half to even, clipped).

    Args:
        image: (H, W, 3) float array, nominally in [0, 1].

    Returns:
        (H, W, 3) uint8 array.
    """
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"expected an (H, W, 3) RGB image, got shape {image.shape}")
    return np.clip(np.rint(image * 255.0), 0, 255).astype(np.uint8)


def encode_png_rgb(image_u8: np.ndarray) -> bytes:
    """Encode an (H, W, 3) uint8 RGB image as an 8-bit 3-channel PNG (stored BGR, as cv2 expects)."""
    if image_u8.dtype != np.uint8 or image_u8.ndim != 3 or image_u8.shape[2] != 3:
        raise ValueError(f"expected (H, W, 3) uint8 RGB, got {image_u8.dtype} {image_u8.shape}")
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(image_u8[:, :, ::-1]),
                           [cv2.IMWRITE_PNG_COMPRESSION, PNG_COMPRESSION])
    if not ok:
        raise RuntimeError("cv2.imencode failed for an RGB PNG")
    return buf.tobytes()


def encode_jpg_rgb(image_u8: np.ndarray, quality: int = 95) -> bytes:
    """Encode an (H, W, 3) uint8 RGB image as JPEG (VKITTI2 stores ``rgb_%05d.jpg``).

    Args:
        image_u8: (H, W, 3) uint8 RGB.
        quality: JPEG quality 0..100 (VKITTI2-like: 95).
    """
    if image_u8.dtype != np.uint8 or image_u8.ndim != 3 or image_u8.shape[2] != 3:
        raise ValueError(f"expected (H, W, 3) uint8 RGB, got {image_u8.dtype} {image_u8.shape}")
    ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(image_u8[:, :, ::-1]),
                           [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise RuntimeError("cv2.imencode failed for a JPEG")
    return buf.tobytes()


def encode_png_u16(depth_u16: np.ndarray) -> bytes:
    """Encode an (H, W) uint16 map as a 16-bit single-channel PNG."""
    if depth_u16.dtype != np.uint16 or depth_u16.ndim != 2:
        raise ValueError(f"expected (H, W) uint16, got {depth_u16.dtype} {depth_u16.shape}")
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(depth_u16),
                           [cv2.IMWRITE_PNG_COMPRESSION, PNG_COMPRESSION])
    if not ok:
        raise RuntimeError("cv2.imencode failed for a 16-bit PNG")
    return buf.tobytes()


def depth_to_u16(depth_m: np.ndarray, scale: float, invalid_value: int = 0,
                 valid: np.ndarray | None = None) -> np.ndarray:
    """Encode metric depth as uint16 ``round(depth * scale)``.

    Args:
        depth_m: (H, W) depth in metres.
        scale: counts per metre (KITTI/VOID: 256; VKITTI2: 100).
        invalid_value: the code written where ``valid`` is False (KITTI/VOID: 0; VKITTI2: 65535).
        valid: (H, W) bool; default ``isfinite(depth) & depth > 0``.

    Returns:
        (H, W) uint16. Valid depths are clipped to [1, 65534] (so they never collide with 0 or 65535).
    """
    depth_m = np.asarray(depth_m, dtype=np.float64)
    if valid is None:
        valid = np.isfinite(depth_m) & (depth_m > 0)
    code = np.clip(np.rint(np.where(valid, depth_m, 0.0) * scale), 1, 65534)
    return np.where(valid, code, invalid_value).astype(np.uint16)


def fmt_row(values) -> str:
    """Format numbers for a text row: integers as ints, floats with 10 significant digits."""
    out = []
    for v in values:
        if isinstance(v, (int, np.integer)):
            out.append(str(int(v)))
        else:
            v = float(v)
            out.append("0" if v == 0.0 else f"{v:.10g}")
    return " ".join(out)
