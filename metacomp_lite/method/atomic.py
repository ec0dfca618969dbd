"""Atomic file writes: a reader never sees a half-written file under its final name.

Every file is written to a temporary name in the destination folder (same file system), flushed and
fsynced, then moved over the final name with ``os.replace`` (atomic on POSIX), and the folder is fsynced so the
rename itself survives a power cut. A crash or ``kill -9`` in the middle leaves at worst a stray
``.<name>.tmp-*`` file that no reader opens (readers open final names only) and that
:func:`clean_stray_temps` removes.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any, Iterable, Iterator

__all__ = ["atomic_path", "write_bytes", "write_text", "write_json", "read_json", "is_temp_name",
           "clean_stray_temps", "fsync_dir", "TEMP_MARK"]

#: Every temporary name made here is ``.<final name>.tmp-<random>[suffix]``.
TEMP_MARK = ".tmp-"
_TEMP_RE = re.compile(r"^\..+\.tmp-[^/]*$")

_UMASK = os.umask(0)
os.umask(_UMASK)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, *, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it is moved onto ``path``, on error removed.

    ``suffix`` (default: the final file's own suffix) keeps writers that infer the format from the
    extension (cv2.imwrite, safetensors) happy.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.tmp-", suffix=suffix if suffix is not None else path.suffix,
                               dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    os.chmod(tmp_path, 0o666 & ~_UMASK)  # mkstemp creates 0600; give the final file the usual permissions
    try:
        yield tmp_path
        with open(tmp_path, "rb+") as fh:  # make the bytes durable before the rename publishes them
            os.fsync(fh.fileno())
        os.replace(tmp_path, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        raise
    fsync_dir(path.parent)


def fsync_dir(folder: str | os.PathLike) -> None:
    """fsync a folder so that a rename inside it is durable (best effort: a no-op where folders cannot be opened)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def is_temp_name(name: str) -> bool:
    """True for the temporary names of this module and of checkpoint folders (``.<name>.tmp-<random>...``)."""
    return bool(_TEMP_RE.match(name))


def clean_stray_temps(folder: str | os.PathLike, *, min_age_s: float = 0.0, recursive: bool = False) -> list[Path]:
    """Remove the temporary files and folders a killed writer left in ``folder``.

    Only names matching :func:`is_temp_name` are touched. Call it where a single writer owns the folder (a run
    folder, before or after a checkpoint); ``min_age_s`` spares temporaries younger than that many seconds, in
    case another writer is still filling one.

    Args:
        folder: the folder to clean (missing: nothing to do).
        min_age_s: only remove entries whose modification time is at least this old (seconds).
        recursive: also clean sub-folders (temporary folders themselves are removed, not entered).

    Returns:
        The removed paths.
    """
    root = Path(folder)
    if not root.is_dir():
        return []
    removed: list[Path] = []
    now = time.time()
    for entry in sorted(root.iterdir()):
        try:
            if is_temp_name(entry.name):
                if now - entry.lstat().st_mtime < min_age_s:
                    continue
                if entry.is_dir() and not entry.is_symlink():
                    shutil.rmtree(entry, ignore_errors=True)
                else:
                    entry.unlink(missing_ok=True)
                removed.append(entry)
            elif recursive and entry.is_dir() and not entry.is_symlink():
                removed.extend(clean_stray_temps(entry, min_age_s=min_age_s, recursive=True))
        except FileNotFoundError:  # removed meanwhile
            continue
    return removed


def write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Atomically write ``data`` to ``path``."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_text(path: str | os.PathLike, text: str) -> None:
    """Atomically write ``text`` (UTF-8) to ``path``."""
    write_bytes(path, text.encode("utf-8"))


def write_json(path: str | os.PathLike, obj: Any) -> None:
    """Atomically write ``obj`` as indented, key-sorted JSON (NaN written as null is *not* done: keep floats)."""
    write_text(path, json.dumps(obj, indent=2, sort_keys=True, default=_json_default) + "\n")


def read_json(path: str | os.PathLike) -> Any:
    """Read a JSON file, with an error that names the file when it is missing or malformed."""
    path = Path(path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: expected a JSON file, found nothing") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as err:  # e.g. a pickle or a binary file under a .json name
        raise ValueError(f"{path}: not valid JSON ({err})") from None


def _json_default(obj: Any) -> Any:
    if isinstance(obj, Path):
        return str(obj)
    if hasattr(obj, "tolist"):  # numpy / torch scalars and arrays
        return obj.tolist()
    if isinstance(obj, (set, frozenset)):
        return sorted(obj)
    raise TypeError(f"cannot write {type(obj).__name__} as JSON")


def save_figure(fig: Any, path_stem: str | os.PathLike, *, dpi: int = 150,
                formats: Iterable[str] = ("png", "pdf")) -> list[Path]:
    """Write ``<path_stem>.png`` (``dpi``) and ``<path_stem>.pdf`` of a matplotlib Figure, each atomically.

    Args:
        fig: the Figure.
        path_stem: destination without extension (a ``.png`` / ``.pdf`` suffix is dropped).
        dpi: raster resolution of the PNG.
        formats: file formats (matplotlib names).
    Returns:
        The written paths, in ``formats`` order.
    """
    stem = Path(path_stem)
    if stem.suffix.lower() in (".png", ".pdf", ".svg"):
        stem = stem.with_suffix("")
    paths = []
    for ext in formats:
        path = stem.parent / f"{stem.name}.{ext}"
        with atomic_path(path, suffix=f".{ext}") as tmp:
            fig.savefig(tmp, format=ext, dpi=dpi, bbox_inches="tight", metadata=_metadata(ext))
        paths.append(path)
    return paths


def _metadata(ext: str) -> dict[str, Any] | None:
    # no creation dates: the same figure gives the same bytes (reviewable diffs)
    if ext == "pdf":
        return {"CreationDate": None}
    if ext == "png":
        return {"Software": None}
    return None
