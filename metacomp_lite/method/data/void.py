"""VOID reader. Layout: docs/data_layouts.md, ``void``.

``root`` is the folder holding ``void_<N>/`` (or a ``void_<N>`` folder itself). The split's six path lists
(``{split}_{image,sparse_depth,validity_map,ground_truth,absolute_pose,intrinsics}.txt`` in ``void_<N>/``, paths
relative to the folder above ``void_<N>``) define the frames; they are grouped into sequences by the folder
after ``data/`` and ordered by their numeric timestamp. Frame ids are the positions in that order. A time gap
larger than ``max_gap`` times the sequence's median frame interval splits the sequence (``<seq>_part0``, ...).
``sparse = sparse_depth / 256`` where ``validity_map > 0``; ``gt = ground_truth / 256``; ``K`` from ``K.txt``
(3x3); ``pose`` from ``absolute_pose/<t>.txt`` (4x4, camera -> world), read per frame.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from .base import FrameOptions, FrameRecord, Sequence, layout_error, sequences_from_runs
from .io import BadFileError, load_matrix_txt, read_depth_png, read_uint16_png

__all__ = ["load_void", "VOID_LISTS"]

VOID_LISTS = ["image", "sparse_depth", "validity_map", "ground_truth", "absolute_pose", "intrinsics"]
_VOID_DIR_RE = re.compile(r"^void_(\d+)$")


def _resolve_void_dir(root: Path, void_points: int | None) -> tuple[Path, Path]:
    """(the void_<N> folder, the base folder the path lists are relative to)."""
    if _VOID_DIR_RE.match(root.name) and (root / "data").is_dir():
        if void_points is not None and root.name != f"void_{int(void_points)}":
            raise ValueError(f"{root}: this is {root.name}, but void_points={void_points} was asked for")
        return root, root.parent
    cands = sorted(p for p in root.iterdir() if p.is_dir() and _VOID_DIR_RE.match(p.name)) if root.is_dir() else []
    if not cands:
        raise layout_error(root, "void", ["void_<N>/ (e.g. void_1500/) with data/ and the "
                                          "{train,test}_*.txt path lists"])
    if void_points is not None:
        want = root / f"void_{int(void_points)}"
        if want not in cands:
            raise FileNotFoundError(f"{want}: not found (present: {[p.name for p in cands]})")
        return want, root
    if len(cands) > 1:
        raise ValueError(f"{root}: several VOID densities present ({[p.name for p in cands]}); "
                         f"pass void_points=N to choose one")
    return cands[0], root


def _read_list(path: Path) -> list[str]:
    if not path.is_file():
        raise FileNotFoundError(f"{path}: VOID path list not found")
    return [ln.strip() for ln in path.read_text().splitlines() if ln.strip()]


def _read_depths(rec: FrameRecord):
    sparse = read_depth_png(rec.sparse, scale=256.0)
    validity = read_uint16_png(rec.validity, what="validity map")
    if validity.shape != sparse.shape:
        raise BadFileError(f"size mismatch: sparse depth {rec.sparse} is {sparse.shape[0]}x{sparse.shape[1]} but "
                         f"validity map {rec.validity} is {validity.shape[0]}x{validity.shape[1]}")
    sparse = np.where(validity > 0, sparse, 0.0).astype(np.float32)
    gt = read_depth_png(rec.gt, scale=256.0)
    return sparse, gt


def _split_by_time(times: np.ndarray, max_gap: float) -> list[np.ndarray]:
    """Index runs of a sorted time array, cut where a step exceeds ``max_gap`` x the median step."""
    if len(times) < 3:
        return [np.arange(len(times))]
    steps = np.diff(times)
    med = float(np.median(steps))
    cuts = np.nonzero(steps > max_gap * med)[0] + 1 if med > 0 else np.zeros(0, dtype=int)
    return np.split(np.arange(len(times)), cuts)


def load_void(root: Path, *, split: str, options: FrameOptions, sequences: set[str] | None = None,
              max_frames: int | None = None, void_points: int | None = None,
              max_gap: float = 1.5, on_bad_frame: str = "error") -> list[Sequence]:
    """Read the sequences of a VOID root (see the module docstring; options in ``load_sequences``).

    With ``on_bad_frame="skip"`` every frame of a selected sequence is read once here (image, depths, validity
    map, pose); a frame with an unreadable file is dropped and splits the sequence like a time gap. Frame ids stay
    the positions in the full time order, so the dropped frame shows as a missing id.
    """
    if split not in ("train", "test"):
        raise ValueError(f"void: split must be 'train' or 'test', got {split!r}")
    void_dir, base = _resolve_void_dir(root, void_points)
    list_paths = {k: void_dir / f"{split}_{k}.txt" for k in VOID_LISTS}
    lists = {k: _read_list(p) for k, p in list_paths.items()}
    n = len(lists["image"])
    for k, lst in lists.items():
        if len(lst) != n:
            raise ValueError(f"{list_paths[k]} has {len(lst)} lines but {list_paths['image']} has {n}; "
                             f"the six {split}_*.txt lists must be parallel")
    k_cache: dict[str, np.ndarray] = {}
    by_seq: dict[str, list[tuple[float, int]]] = {}
    for j in range(n):
        img = lists["image"][j]
        parts = Path(img).parts
        if "data" not in parts or parts.index("data") + 1 >= len(parts):
            raise ValueError(f"{list_paths['image']}: line {j + 1} ({img!r}) is not a .../data/<sequence>/... path")
        seq = parts[parts.index("data") + 1]
        stem = Path(img).stem
        for k in ("sparse_depth", "validity_map", "ground_truth", "absolute_pose"):
            p = Path(lists[k][j])
            if p.stem != stem or seq not in p.parts:
                raise ValueError(f"{list_paths[k]}: line {j + 1} ({lists[k][j]!r}) does not match the image "
                                 f"{img!r} of {list_paths['image']} (same sequence and timestamp expected)")
        try:
            t = float(stem)
        except ValueError:
            raise ValueError(f"{list_paths['image']}: line {j + 1}: {img!r} is not named <timestamp>.png") from None
        by_seq.setdefault(seq, []).append((t, j))
    out: list[Sequence] = []
    for seq in sorted(by_seq):
        if sequences is not None and seq not in sequences and not any(s.startswith(seq + "_part")
                                                                      for s in sequences):
            continue
        entries = sorted(by_seq[seq])
        times = np.array([t for t, _ in entries])
        if len(np.unique(times)) != len(times):
            raise ValueError(f"{list_paths['image']}: sequence {seq!r} lists a timestamp twice")
        records: dict[int, FrameRecord] = {}
        for idx, (t, j) in enumerate(entries):
            kpath = lists["intrinsics"][j]
            if kpath not in k_cache:
                k_cache[kpath] = load_matrix_txt(base / kpath, (3, 3), what="intrinsics (K.txt)")
            records[idx] = FrameRecord(frame=idx, image=base / lists["image"][j],
                                       sparse=base / lists["sparse_depth"][j], gt=base / lists["ground_truth"][j],
                                       validity=base / lists["validity_map"][j], K=k_cache[kpath],
                                       pose=base / lists["absolute_pose"][j], extra={"timestamp": t})
        out += sequences_from_runs(seq, "void", records, [list(map(int, r)) for r in _split_by_time(times, max_gap)],
                                   {}, options=options, read_depths=_read_depths, skip=on_bad_frame == "skip",
                                   n_total=len(records), sequences=sequences, max_frames=max_frames, has_pose=True,
                                   meta=lambda recs: {"void": void_dir.name, "split": split,
                                                      "timestamps": [rec.extra["timestamp"] for rec in recs]})
    return out
