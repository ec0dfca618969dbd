"""Executed notebooks for readers: a copy of every notebook ``make reproduce`` ran, with its outputs and figures,
small enough to share or publish with a run's results (``make reproduce`` writes them to ``OUT/notebooks_clean/``,
beside the results; the repository itself commits no notebook with outputs), so that a finished run can be stepped
through without running it.

The copy is the executed notebook (``OUT/notebooks/NN_name.ipynb``) cleaned of what only a live kernel needs:

* widget state (``metadata.widgets``) and widget outputs (a tqdm bar in Jupyter); the text of a progress bar that
  wrote to a stream is reduced to its last state (what follows the last carriage return of each line);
* the per-cell timestamps of papermill and Jupyter (``metadata.papermill``, ``metadata.execution``) and the
  notebook's local paths (``metadata.papermill.input_path`` / ``output_path``); the parameters and the duration stay;
* embedded PNG images larger than ``max_image_bytes`` are downscaled (area interpolation) until they fit.

The sources in ``notebooks/`` are never written: an export into that folder is refused. All copies in the target
folder together must stay within ``max_total_bytes`` (default 5 MiB); a copy that would pass the cap is not
written and :class:`ExportTooLarge` names it, its largest outputs and the sizes.
"""

from __future__ import annotations

import base64
import json
import math
import os
from pathlib import Path
from typing import Any

from ..method import atomic
from ..study import run_specs

#: The cap on all exported notebooks of one folder together, in bytes (5 MiB).
MAX_TOTAL_BYTES = 5 * 1024 * 1024
#: An embedded PNG larger than this (bytes, base64-decoded) is downscaled until it fits.
MAX_IMAGE_BYTES = 150_000
#: Output MIME types that only a live Jupyter front end can show.
WIDGET_MIMES = ("application/vnd.jupyter.widget-view+json", "application/vnd.jupyter.widget-state+json")
#: The notebook-level papermill metadata that is kept (the rest are local paths and timestamps).
KEEP_PAPERMILL = ("parameters", "duration", "version", "exception")


class ExportTooLarge(ValueError):
    """An exported notebook would bring its folder over the size cap; nothing was written.

    Attributes:
        path: the copy that was not written.
        size: its size in bytes; total: the folder's total with it, in bytes; cap: the cap in bytes.
    """

    def __init__(self, message: str, *, path: Path, size: int, total: int, cap: int) -> None:
        super().__init__(message)
        self.path, self.size, self.total, self.cap = path, size, total, cap


def _last_states(text: str) -> str:
    """Each line's text after its last carriage return: a progress bar's final state, not its every redraw."""
    return "\n".join(line.rsplit("\r", 1)[-1] for line in text.split("\n"))


def shrink_png(data: bytes, max_bytes: int = MAX_IMAGE_BYTES) -> bytes:
    """``data`` (a PNG file's bytes) downscaled until its PNG is at most ``max_bytes`` bytes (or 64 px wide).

    Returns the input unchanged when it already fits or cannot be decoded.
    """
    import cv2  # noqa: PLC0415
    import numpy as np  # noqa: PLC0415

    if len(data) <= max_bytes:
        return data
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None:
        return data
    h, w = image.shape[:2]
    out, scale = data, 1.0
    while len(out) > max_bytes and w * scale > 64:
        scale *= 0.9 * math.sqrt(max_bytes / len(out))  # PNG size grows roughly with the pixel count
        size = (max(1, round(w * scale)), max(1, round(h * scale)))
        ok, buf = cv2.imencode(".png", cv2.resize(image, size, interpolation=cv2.INTER_AREA),
                               [cv2.IMWRITE_PNG_COMPRESSION, 9])
        if not ok:
            return data
        out = buf.tobytes()
    return out


def _clean_output(out: dict[str, Any], max_image_bytes: int) -> dict[str, Any] | None:
    """One output cleaned (see the module docstring); None when nothing worth showing is left."""
    if out.get("output_type") == "stream":
        text = _last_states("".join(out.get("text", "")) if isinstance(out.get("text"), list) else out.get("text", ""))
        return {**out, "text": text} if text.strip() else None
    data = out.get("data")
    if not isinstance(data, dict):
        return out
    if any(m in data for m in WIDGET_MIMES):  # what is left is the widget's text/plain repr ("HBox(...)")
        return None
    data = dict(data)
    png = data.get("image/png")
    if isinstance(png, str):
        raw = base64.b64decode(png)
        small = shrink_png(raw, max_image_bytes)
        if small is not raw:
            data["image/png"] = base64.b64encode(small).decode("ascii")
            out = {**out, "metadata": {k: v for k, v in out.get("metadata", {}).items() if k != "image/png"}}
    return {**out, "data": data}


def clean_notebook(nb: dict[str, Any], *, max_image_bytes: int = MAX_IMAGE_BYTES) -> dict[str, Any]:
    """A copy of an executed notebook (nbformat 4 JSON) without widget state, progress redraws, timestamps and
    local paths, and with its large PNGs downscaled (module docstring); cells, sources and other outputs as they
    are."""
    meta = {k: v for k, v in nb.get("metadata", {}).items() if k != "widgets"}
    if isinstance(meta.get("papermill"), dict):
        meta["papermill"] = {k: v for k, v in meta["papermill"].items() if k in KEEP_PAPERMILL}
    cells = []
    for cell in nb.get("cells", []):
        cell = {**cell, "metadata": {k: v for k, v in cell.get("metadata", {}).items()
                                     if k not in ("papermill", "execution")}}
        if "outputs" in cell:
            cleaned = (_clean_output(o, max_image_bytes) for o in cell["outputs"])
            cell["outputs"] = [o for o in cleaned if o is not None]
        cells.append(cell)
    return {**nb, "metadata": meta, "cells": cells}


def _largest_outputs(nb: dict[str, Any], k: int = 3) -> str:
    sizes = [(len(json.dumps(o)), i) for i, c in enumerate(nb.get("cells", [])) for o in c.get("outputs", [])]
    return ", ".join(f"cell {i}: {n / 1e6:.2f} MB" for n, i in sorted(sizes, reverse=True)[:k]) or "no outputs"


def export_notebook(executed: str | os.PathLike, dest_dir: str | os.PathLike, *,
                    max_total_bytes: int = MAX_TOTAL_BYTES, max_image_bytes: int = MAX_IMAGE_BYTES) -> Path:
    """Write the cleaned copy of the executed notebook ``executed`` to ``dest_dir/<same name>``; return its path.

    Args:
        executed: an executed notebook (papermill's output, e.g. ``OUT/notebooks/05_online_adaptation.ipynb``).
        dest_dir: the readers' folder (``make reproduce``: ``OUT/notebooks_clean``); created when missing.
        max_total_bytes: the cap on all ``*.ipynb`` of ``dest_dir`` together with this copy (bytes; the copy
            replaces one of the same name).
        max_image_bytes: the size above which an embedded PNG is downscaled (bytes).
    Raises:
        ValueError: ``dest_dir`` is the notebooks' source folder, or ``executed`` is not notebook JSON.
        ExportTooLarge: the copy would bring ``dest_dir`` over ``max_total_bytes``; nothing is written.
    """
    src, dest_dir = Path(executed), Path(dest_dir)
    if dest_dir.resolve() == run_specs.NOTEBOOK_DIR.resolve():
        raise ValueError(f"{dest_dir}: is the notebooks' source folder, which stays without outputs; export the "
                         "executed copies elsewhere (make reproduce: OUT/notebooks_clean)")
    try:
        nb = json.loads(src.read_text(encoding="utf-8"))
    except (OSError, ValueError) as err:
        raise ValueError(f"{src}: not an executed notebook to export ({err})") from None
    clean = clean_notebook(nb, max_image_bytes=max_image_bytes)
    text = json.dumps(clean, indent=1, ensure_ascii=False) + "\n"
    dest = dest_dir / src.name
    size = len(text.encode("utf-8"))
    others = sum(p.stat().st_size for p in dest_dir.glob("*.ipynb") if p.name != dest.name) if dest_dir.is_dir() else 0
    if others + size > max_total_bytes:
        raise ExportTooLarge(
            f"{dest}: not written: the executed notebook is {size / 1e6:.2f} MB after cleaning, and with the "
            f"{others / 1e6:.2f} MB already in {dest_dir} it passes the cap of {max_total_bytes / 1e6:.2f} MB "
            f"(largest outputs: {_largest_outputs(clean)}); display less in that notebook, or lower max_image_bytes",
            path=dest, size=size, total=others + size, cap=max_total_bytes)
    dest_dir.mkdir(parents=True, exist_ok=True)
    atomic.write_text(dest, text)
    return dest


def folder_bytes(dest_dir: str | os.PathLike) -> int:
    """The total size of the exported notebooks (``*.ipynb``) in ``dest_dir``, in bytes (0 when missing)."""
    d = Path(dest_dir)
    return sum(p.stat().st_size for p in d.glob("*.ipynb")) if d.is_dir() else 0
