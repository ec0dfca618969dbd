"""Dataset readers: one entry point, :func:`load_sequences`, for the KITTI, VKITTI2 and VOID layouts.

The same readers serve the real datasets and the procedural worlds of ``data_prep/worlds`` (written in the same
layouts, docs/data_layouts.md). Sequences read their files lazily, so opening a huge root is cheap.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Iterable

from .. import defaults as D
from .base import ON_BAD_FRAME, FrameOptions, FrameRecord, Sequence
from .io import BadFileError
from .kitti import load_kitti
from .triplets import TripletDataset, pair_t, pair_t1
from .vkitti2 import load_vkitti2
from .void import load_void

__all__ = ["load_sequences", "Sequence", "FrameRecord", "TripletDataset", "pair_t", "pair_t1", "KINDS", "BadFileError",
           "ON_BAD_FRAME", "SPARSE_PATTERNS"]

KINDS = ("kitti", "vkitti2", "void")


def _name_set(values: Iterable[Any] | str | int | None) -> set[str] | None:
    if values is None:
        return None
    if isinstance(values, (str, int)):
        values = [values]
    return {str(v) for v in values}


#: how load_sequences draws VKITTI2's sparse input from its ground truth
SPARSE_PATTERNS = ("binomial", "scan", "mix", "scan_thinned", "scan_mix")


def load_sequences(kind: str, root: str | os.PathLike, *, split: str | None = None,
                   scenes: Iterable[str | int] | None = None, conditions: Iterable[str] | None = None,
                   sequences: Iterable[str] | None = None, max_frames: int | None = None,
                   crop: tuple[int, int] | list[int] | None = None, downscale: int = 1,
                   sparse_density: float | None = None, resample_density: float | None = None,
                   sparse_seed: int = 0, sparse_pattern: str = "binomial", check_max_255: bool = True,
                   scan_density: float = D.SCAN_THINNED_FROM, camera: int | None = None,
                   void_points: int | None = None, void_max_gap: float = 1.5,
                   on_bad_frame: str = "error") -> list[Sequence]:
    """Open the sequences of a dataset root.

    Args:
        kind: ``"kitti"``, ``"vkitti2"`` or ``"void"`` (layouts: docs/data_layouts.md).
        root: the dataset root.
        split: kitti ``"train"`` / ``"val"`` (default ``"val"``) / ``"val_selection_cropped"``; void ``"train"``
            (default) / ``"test"``; ignored for vkitti2.
        scenes: vkitti2 scene filter (``"Scene01"``, ``"01"`` or ``1``).
        conditions: vkitti2 condition filter (``"clone"``, ``"fog"``, ...).
        sequences: sequence-name filter; a base name (drive, ``Scene01_clone``, VOID sequence) also selects its
            ``_part<k>`` pieces.
        max_frames: keep only the first N frames of each sequence.
        crop: ``(H, W)`` KITTI-style bottom crop, horizontally centred (``left = (W0 - W) // 2``); K adjusted.
        downscale: integer f >= 1 applied after the crop: image by area averaging, depth maps by the nearest
            (smallest positive) depth per f x f block; K adjusted (``fx / f``, ``cx = (cx + 0.5) / f - 0.5``).
        sparse_density: vkitti2: binomial keep-probability of each valid depth pixel (default
            ``defaults.TRAIN_DENSITY``, the paper's 5 %); with ``sparse_pattern="scan"``, the fraction of the image's
            pixels the scanner aims at. kitti / void: only with ``sparse_pattern="mix"`` (required there), the
            keep-probability of the binomial frames.
        sparse_pattern: vkitti2: ``"binomial"`` (the paper's random 5 % of the ground truth) or ``"scan"``
            (a 64-beam LiDAR-like scan of the ground truth, :func:`metacomp_lite.method.sparsify.scan_sparsify`:
            rings as the kitti-like world's simulated LiDAR; deterministic) or ``"mix"`` (each frame one of the two,
            by a fair coin seeded by ``sparse_seed``, the video and the frame: a DepthNet that sees both patterns) or
            ``"scan_thinned"`` (the scan aimed at ``scan_density`` of the pixels, thinned at random to
            ``sparse_density``: rings with gaps, the pattern of a LiDAR thinned as the real target's protocol thins
            it) or ``"scan_mix"`` (each frame ``"scan"`` or ``"scan_thinned"`` by the same seeded coin).
            kitti / void, whose sparse input is on disk: ``"binomial"`` (the default) reads the files as they are;
            ``"mix"`` makes each frame, by the same seeded coin, either the file's map or a binomial
            ``sparse_density`` of the frame's ground truth (the sensor's pattern and the paper's synthetic one, so
            that a kitti-pretrained DepthNet also sees the pattern Table V evaluates on; frames without ground truth
            keep the file's).
        resample_density: any kind: thin the sparse map to this fraction of the image pixels
            (:func:`metacomp_lite.method.sparsify.resample_to_density`; warns and keeps all points when the map is
            already sparser).
        scan_density: vkitti2, patterns ``"scan_thinned"`` / ``"scan_mix"``: the fraction of the pixels the scanner
            aims at before the thinning (default ``defaults.SCAN_THINNED_FROM``); must exceed ``sparse_density``.
        sparse_seed: seed of the sparse draws; each frame's draw depends on ``(sparse_seed, key, frame)`` only, with
            key = the VKITTI2 scene or the sequence name.
        check_max_255: kitti only: reject depth PNGs whose largest value is <= 255 (KITTI devkit's 8-bit check;
            default on).
        camera: vkitti2 camera index (default 0 = ``Camera_0``).
        void_points: which ``void_<N>`` folder to read when the root holds several.
        void_max_gap: void: split a sequence where the time step exceeds this multiple of its median step.
        on_bad_frame: ``"error"`` (default): files are read lazily and an unreadable one raises when its frame is
            read, naming the file. ``"skip"``: every frame of the selected sequences is read once now; a frame with
            an unreadable or missing image/depth/validity/pose file (:class:`BadFileError` or
            ``FileNotFoundError``) is dropped, splits its sequence there like a gap (``<name>_part<k>``), is listed
            in the owning part's ``seq.skipped`` as ``(frame id, message)`` and reported by one ``RuntimeWarning``
            per sequence. Calibration / intrinsics errors and option errors are never skipped.

    Returns:
        The sequences (:class:`Sequence`), sorted by name. Items: ``image`` (3,H,W), ``sparse`` and ``gt`` (1,H,W)
        metres, ``K`` (3,3), ``pose`` (4,4 camera-to-world; vkitti2 and void), ``video``, ``frame``.

    Raises:
        ValueError: unknown kind, an option that does not apply, a root of another layout, or no sequence
            matching the filters. File-level problems raise errors naming the file (:class:`BadFileError`, a
            ``ValueError``; ``FileNotFoundError``).
    """
    if kind not in KINDS:
        raise ValueError(f"load_sequences: kind must be one of {KINDS}, got {kind!r}")
    root = Path(root)
    if not root.exists():
        raise FileNotFoundError(f"{root}: dataset root not found")
    if crop is not None:
        crop = tuple(int(c) for c in crop)
        if len(crop) != 2 or min(crop) <= 0:
            raise ValueError(f"load_sequences: crop must be (H, W) with positive sizes, got {crop}")
    if int(downscale) != downscale or int(downscale) < 1:
        raise ValueError(f"load_sequences: downscale must be an integer >= 1, got {downscale}")
    if on_bad_frame not in ON_BAD_FRAME:
        raise ValueError(f"load_sequences: on_bad_frame must be one of {ON_BAD_FRAME}, got {on_bad_frame!r}")
    if max_frames is not None and int(max_frames) < 1:
        raise ValueError(f"load_sequences: max_frames must be >= 1, got {max_frames}")
    if sparse_density is not None and kind != "vkitti2" and sparse_pattern != "mix":
        raise ValueError(f"load_sequences: sparse_density applies to vkitti2 only (kind {kind!r} has sparse "
                         f"inputs on disk; with sparse_pattern='mix' it is the binomial frames' density); use "
                         f"resample_density to thin them")
    if kind != "vkitti2" and (scenes is not None or conditions is not None or camera is not None):
        raise ValueError(f"load_sequences: scenes / conditions / camera apply to vkitti2 only, not {kind!r}")
    for name, d in (("sparse_density", sparse_density), ("resample_density", resample_density)):
        if d is not None and not 0.0 <= float(d) <= 1.0:
            raise ValueError(f"load_sequences: {name} must be a fraction in [0, 1], got {d}")
    if sparse_pattern not in SPARSE_PATTERNS:
        raise ValueError(f"load_sequences: sparse_pattern must be one of {SPARSE_PATTERNS}, got {sparse_pattern!r}")
    if sparse_pattern.startswith("scan") and kind != "vkitti2":
        raise ValueError(f"load_sequences: sparse_pattern {sparse_pattern!r} applies to vkitti2 only (kind {kind!r} "
                         "has sparse input files: 'binomial' reads them, 'mix' mixes them with a binomial of the "
                         "ground truth)")
    if sparse_pattern == "mix" and kind != "vkitti2" and sparse_density is None:
        raise ValueError(f"load_sequences: sparse_pattern 'mix' on {kind!r} needs sparse_density (the binomial "
                         "frames' keep-probability of the ground truth, e.g. 0.05)")
    if kind == "vkitti2" and sparse_density is None:
        sparse_density = D.TRAIN_DENSITY
    if sparse_pattern in ("scan_thinned", "scan_mix") and not float(sparse_density) < float(scan_density) <= 1.0:
        raise ValueError(f"load_sequences: sparse_pattern {sparse_pattern!r} thins a scan aimed at scan_density of the "
                         f"pixels to sparse_density, so scan_density must lie in (sparse_density, 1]; got "
                         f"scan_density={scan_density}, sparse_density={sparse_density}")
    options = FrameOptions(crop=crop, downscale=int(downscale),
                           sparse_density=None if sparse_density is None else float(sparse_density),
                           resample_density=None if resample_density is None else float(resample_density),
                           sparse_seed=int(sparse_seed), sparse_pattern=str(sparse_pattern),
                           scan_density=float(scan_density))
    names = _name_set(sequences)
    mf = None if max_frames is None else int(max_frames)
    if kind == "kitti":
        seqs = load_kitti(root, split=split or "val", options=options, sequences=names, max_frames=mf,
                          check_max_255=check_max_255, on_bad_frame=on_bad_frame)
    elif kind == "vkitti2":
        seqs = load_vkitti2(root, options=options, scenes=_name_set(scenes), conditions=_name_set(conditions),
                            sequences=names, max_frames=mf, camera=0 if camera is None else int(camera),
                            on_bad_frame=on_bad_frame)
    else:
        seqs = load_void(root, split=split or "train", options=options, sequences=names, max_frames=mf,
                         void_points=void_points, max_gap=float(void_max_gap), on_bad_frame=on_bad_frame)
    if not seqs:
        raise ValueError(f"{root}: no {kind} sequences match split={split!r}, scenes={scenes}, "
                         f"conditions={conditions}, sequences={sequences}")
    return sorted(seqs, key=lambda s: s.name)
