"""File-level readers and writers shared by the dataset readers, the converters and the test fixtures.

Every reader checks what it reads and raises an error naming the file: missing file (``FileNotFoundError``),
truncated or corrupt PNG/JPEG, an 8-bit depth PNG, non-finite numbers, a missing or malformed calibration key
(:class:`BadFileError`, a ``ValueError``).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Iterable

import cv2
import numpy as np

__all__ = [
    "BadFileError",
    "read_image_file",
    "read_rgb",
    "read_uint16_png",
    "read_depth_png",
    "write_depth_png",
    "write_rgb",
    "read_calib_file",
    "calib_array",
    "write_calib_file",
    "load_matrix_txt",
    "load_pose_txt",
    "check_finite",
    "check_same_size",
]

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_IEND = b"IEND\xaeB`\x82"


class BadFileError(ValueError):
    """A file exists but its content is not what the reader expects (truncated or corrupt image, 8-bit depth,
    wrong size, non-finite or malformed numbers). The message names the file and what was expected.

    A subclass of ``ValueError``, so callers that catch ``ValueError`` keep working; readers with
    ``on_bad_frame="skip"`` catch exactly this (and ``FileNotFoundError``) to drop a frame, never a configuration
    error such as a crop larger than the image.
    """


def _read_bytes(path: Path) -> bytes:
    if not path.is_file():
        raise FileNotFoundError(f"{path}: file not found")
    return path.read_bytes()


def _check_container(path: Path, data: bytes) -> None:
    """Reject truncated files that decoders may silently pad (libjpeg fills a cut JPEG with grey)."""
    if data.startswith(_PNG_SIGNATURE):
        if not data.rstrip(b"\x00").endswith(_PNG_IEND):
            raise BadFileError(f"{path}: truncated or corrupt PNG (no IEND chunk at the end of the file)")
    elif data.startswith(b"\xff\xd8"):
        if not data.rstrip(b"\x00\r\n ").endswith(b"\xff\xd9"):
            raise BadFileError(f"{path}: truncated or corrupt JPEG (no end-of-image marker)")
    elif len(data) == 0:
        raise BadFileError(f"{path}: empty file (expected a PNG or JPEG image)")


def read_image_file(path: str | os.PathLike, flags: int = cv2.IMREAD_UNCHANGED) -> np.ndarray:
    """Decode a PNG/JPEG file with OpenCV after checking it is complete.

    Args:
        path: image file.
        flags: ``cv2.imdecode`` flags (default ``IMREAD_UNCHANGED``: keeps 16 bits and the channel count).

    Returns:
        The decoded array (``(H,W)`` or ``(H,W,C)``, OpenCV channel order BGR(A)).

    Raises:
        FileNotFoundError: the file does not exist.
        ValueError: the file is empty, truncated or cannot be decoded.
    """
    path = Path(path)
    data = _read_bytes(path)
    _check_container(path, data)
    img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), flags)
    if img is None or img.size == 0:
        raise BadFileError(f"{path}: corrupt or truncated image (OpenCV could not decode it)")
    return img


def read_rgb(path: str | os.PathLike) -> np.ndarray:
    """Read an 8-bit (or 16-bit) colour image as RGB float32 in [0, 1].

    Args:
        path: PNG or JPEG file with 3 (or 4; alpha dropped) channels.

    Returns:
        ``(H,W,3)`` float32 RGB in [0, 1].
    """
    img = read_image_file(path)
    if img.ndim != 3 or img.shape[2] not in (3, 4):
        raise BadFileError(f"{path}: expected a colour image with 3 channels, got shape {img.shape}")
    img = cv2.cvtColor(img[:, :, :3], cv2.COLOR_BGR2RGB)
    if img.dtype == np.uint8:
        return img.astype(np.float32) / 255.0
    if img.dtype == np.uint16:
        return img.astype(np.float32) / 65535.0
    raise BadFileError(f"{path}: unsupported image dtype {img.dtype} (expected 8- or 16-bit)")


def read_uint16_png(path: str | os.PathLike, *, what: str = "depth") -> np.ndarray:
    """Read a single-channel 16-bit PNG as its raw ``uint16`` values.

    Args:
        path: PNG file.
        what: what the file holds, for the error messages.

    Returns:
        ``(H,W)`` uint16.

    Raises:
        ValueError: the PNG is 8-bit, has several channels, or is not a valid PNG.
    """
    img = read_image_file(path, cv2.IMREAD_UNCHANGED)
    if img.dtype == np.uint8:
        raise BadFileError(f"{path}: {what} PNG is 8-bit; expected a 16-bit single-channel PNG (uint16)")
    if img.dtype != np.uint16:
        raise BadFileError(f"{path}: {what} PNG has dtype {img.dtype}; expected uint16")
    if img.ndim != 2:
        raise BadFileError(f"{path}: {what} PNG has {img.shape[2]} channels; expected a single channel")
    return img


def read_depth_png(path: str | os.PathLike, *, scale: float, invalid_value: int | None = None,
                   check_max_255: bool = False) -> np.ndarray:
    """Read a 16-bit depth PNG as metres.

    Args:
        path: depth PNG.
        scale: stored value per metre (KITTI, VOID: 256; VKITTI2: 100).
        invalid_value: a stored value that also means "no depth" besides 0 (VKITTI2: 65535).
        check_max_255: raise if the largest value is in 1..255 (KITTI devkit's guard against depth maps that were
            saved as 8-bit and widened); an all-zero map (no measurement) is accepted.

    Returns:
        ``(H,W)`` float32 metres, ``0`` where there is no depth.

    Raises:
        FileNotFoundError: no such file.
        BadFileError: truncated/corrupt PNG, an 8-bit or multi-channel PNG, or the devkit check failed.
    """
    raw = read_uint16_png(path, what="depth")
    # An all-zero map (no measurement at all, e.g. a LiDAR dropout) reads the same in 8 and 16 bits: it is
    # accepted, unlike the devkit's bare assert (docs/decisions.md).
    if check_max_255 and 0 < int(raw.max()) <= 255:
        raise BadFileError(
            f"{path}: the largest depth value is {int(raw.max())} <= 255, which looks like an 8-bit depth map "
            f"(KITTI devkit check; KITTI depth is uint16 = metres * 256). Pass check_max_255=False to accept it.")
    depth = raw.astype(np.float32) / np.float32(scale)
    if invalid_value is not None:
        depth[raw == invalid_value] = 0.0
    return depth


def write_depth_png(path: str | os.PathLike, depth_m: np.ndarray, *, scale: float = 256.0,
                    invalid_value: int | None = None) -> None:
    """Write metres as a 16-bit PNG (``round(depth * scale)``; 0 = none).

    Args:
        path: destination PNG (parent folders are created).
        depth_m: ``(H,W)`` depth in metres, ``0`` (or NaN) = none.
        scale: stored value per metre (256 KITTI/VOID, 100 VKITTI2).
        invalid_value: value written where depth is 0 (VKITTI2: 65535); default 0.

    Depths above ``65534 / scale`` are clipped to that value (KITTI: 255.99 m); a positive depth never
    rounds down to 0 (it becomes 1).
    """
    d = np.nan_to_num(np.asarray(depth_m, dtype=np.float64), nan=0.0, posinf=0.0, neginf=0.0)
    valid = d > 0
    raw = np.clip(np.round(d * scale), 1, 65534).astype(np.uint16)
    raw = np.where(valid, raw, np.uint16(invalid_value or 0)).astype(np.uint16)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), raw):
        raise OSError(f"{path}: could not write the depth PNG")


def write_rgb(path: str | os.PathLike, image: np.ndarray, *, quality: int = 95) -> None:
    """Write an RGB image (``(H,W,3)`` uint8, or float in [0, 1]) as PNG or JPEG (by the file suffix)."""
    img = np.asarray(image)
    if img.dtype != np.uint8:
        img = np.clip(np.round(img.astype(np.float64) * 255.0), 0, 255).astype(np.uint8)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"{path}: write_rgb expects (H,W,3), got {img.shape}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    params = [cv2.IMWRITE_JPEG_QUALITY, int(quality)] if path.suffix.lower() in (".jpg", ".jpeg") else []
    if not cv2.imwrite(str(path), cv2.cvtColor(img, cv2.COLOR_RGB2BGR), params):
        raise OSError(f"{path}: could not write the image")


def check_finite(arr: np.ndarray, path: str | os.PathLike, what: str = "values") -> np.ndarray:
    """Raise ``ValueError`` naming ``path`` if ``arr`` holds NaN or inf; return ``arr``."""
    a = np.asarray(arr)
    if np.issubdtype(a.dtype, np.floating) and not np.all(np.isfinite(a)):
        n = int(np.size(a) - np.count_nonzero(np.isfinite(a)))
        raise BadFileError(f"{path}: {what} contain {n} non-finite number(s) (NaN or inf)")
    return arr


def check_same_size(ref_shape: tuple[int, int], ref_path, other_shape: tuple[int, int], other_path,
                    what: str = "depth") -> None:
    """Raise ``ValueError`` naming both files and sizes if the two ``(H,W)`` shapes differ."""
    if tuple(ref_shape[:2]) != tuple(other_shape[:2]):
        raise BadFileError(
            f"size mismatch: image {ref_path} is {ref_shape[0]}x{ref_shape[1]} (HxW) but {what} {other_path} is "
            f"{other_shape[0]}x{other_shape[1]}")


def read_calib_file(path: str | os.PathLike) -> dict[str, str]:
    """Read a KITTI-style calibration file of ``KEY: v v v ...`` lines.

    Args:
        path: e.g. ``calib_cam_to_cam.txt`` or ``calib_velo_to_cam.txt``.

    Returns:
        ``{key: value string}`` in file order (lines without ``:`` and blank lines are skipped).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: calibration file not found")
    out: dict[str, str] = {}
    for line in path.read_text().splitlines():
        if ":" not in line or line.lstrip().startswith("#"):
            continue
        key, value = line.split(":", 1)
        out[key.strip()] = value.strip()
    return out


def calib_array(calib: dict[str, str], key: str, path: str | os.PathLike, shape: tuple[int, ...]) -> np.ndarray:
    """One numeric entry of a calibration dict, checked and reshaped.

    Args:
        calib: from :func:`read_calib_file`.
        key: e.g. ``"P_rect_02"`` (12 numbers, reshaped to ``(3,4)``).
        path: the file the dict came from (for error messages).
        shape: expected shape; the number of values must equal its product.

    Returns:
        float64 array of ``shape``.

    Raises:
        ValueError: the key is missing, not numeric, has the wrong count, or holds NaN/inf.
    """
    if key not in calib:
        raise BadFileError(f"{path}: calibration key {key!r} is missing (keys present: {sorted(calib)})")
    try:
        values = np.array([float(v) for v in calib[key].split()], dtype=np.float64)
    except ValueError:
        raise BadFileError(f"{path}: calibration key {key!r} is malformed: {calib[key]!r} is not a list of "
                           "numbers") from None
    n = int(np.prod(shape))
    if values.size != n:
        raise BadFileError(f"{path}: calibration key {key!r} has {values.size} numbers, expected {n} "
                         f"(shape {shape})")
    check_finite(values, path, f"calibration key {key!r}")
    return values.reshape(shape)


def write_calib_file(path: str | os.PathLike, entries: Iterable[tuple[str, str | np.ndarray]]) -> None:
    """Write ``KEY: v v v`` lines (arrays are flattened row-major, ``%e`` format like KITTI's files)."""
    lines = []
    for key, value in entries:
        if isinstance(value, str):
            text = value
        else:
            text = " ".join(f"{float(v):.9e}" for v in np.asarray(value, dtype=np.float64).ravel())
        lines.append(f"{key}: {text}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")


def load_matrix_txt(path: str | os.PathLike, shape: tuple[int, int], *, what: str = "matrix") -> np.ndarray:
    """Read a whitespace-separated numeric text file (``np.loadtxt``) of a given shape.

    Args:
        path: e.g. VOID's ``K.txt`` (3x3) or ``absolute_pose/<t>.txt`` (4x4), or KITTI's 9-number intrinsics.
        shape: expected shape; a file with the same number of values in another layout is reshaped.
        what: for the error messages.

    Returns:
        float64 array of ``shape``.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: {what} file not found")
    try:
        arr = np.loadtxt(path, dtype=np.float64, ndmin=1)
    except ValueError as exc:
        raise BadFileError(f"{path}: {what} file is malformed ({exc})") from None
    if arr.size != int(np.prod(shape)):
        raise BadFileError(f"{path}: {what} file holds {arr.size} numbers, expected {int(np.prod(shape))} "
                         f"(shape {shape})")
    check_finite(arr, path, what)
    return arr.reshape(shape)


def load_pose_txt(path: str | os.PathLike) -> np.ndarray:
    """Read a camera pose text file: a 4x4 matrix (or 3x4, completed with ``0 0 0 1``).

    Args:
        path: e.g. VOID's ``absolute_pose/<timestamp>.txt`` (camera -> world).

    Returns:
        ``(4,4)`` float64 with last row ``[0, 0, 0, 1]``.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: pose file not found")
    try:
        arr = np.loadtxt(path, dtype=np.float64, ndmin=1)
    except ValueError as exc:
        raise BadFileError(f"{path}: pose file is malformed ({exc})") from None
    if arr.size == 12:
        arr = np.concatenate([arr.reshape(3, 4), [[0.0, 0.0, 0.0, 1.0]]])
    elif arr.size == 16:
        arr = arr.reshape(4, 4)
    else:
        raise BadFileError(f"{path}: pose file holds {arr.size} numbers, expected a 4x4 (16) or 3x4 (12) matrix")
    check_finite(arr, path, "pose")
    if not np.allclose(arr[3], [0.0, 0.0, 0.0, 1.0], atol=1e-6):
        raise BadFileError(f"{path}: pose is not a rigid 4x4 transform (last row {arr[3].tolist()}, expected 0 0 0 1)")
    return arr
