"""The sequence type shared by the readers, and the per-frame transforms (crop, downscale, sparsification).

A :class:`Sequence` holds one :class:`FrameRecord` (file paths, intrinsics, pose source) per frame and reads the
files only in ``__getitem__``. Every frame goes through the same steps:

1. read the image and the depth maps at full resolution (the reader's ``read_depths`` knows the encoding);
2. check that every map has the image's size;
3. ``crop=(H, W)``: KITTI-style bottom crop, horizontally centred (top = H0 - H, left = (W0 - W) // 2), K via
   :func:`metacomp_lite.method.geometry.crop_intrinsics`;
4. ``downscale=f``: image by block mean (``cv2.INTER_AREA``), depth by the nearest (smallest positive) depth of
   each f x f block, K via :func:`metacomp_lite.method.geometry.resize_intrinsics` with ``1/f``;
5. a sparse map derived from the ground truth (VKITTI2: binomial, ``sparse_density``) and then, for any kind,
   ``resample_density`` thinning -- both seeded by ``(sparse_seed, seed key, frame)``.
"""

from __future__ import annotations

import warnings

import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import cv2
import numpy as np
import torch

from ..defaults import SCAN_THINNED_FROM
from ..geometry import crop_intrinsics, resize_intrinsics
from ..sparsify import binomial_sparsify, resample_to_density, scan_sparsify
from .io import BadFileError, check_same_size, load_matrix_txt, load_pose_txt, read_rgb

__all__ = ["FrameRecord", "FrameOptions", "Sequence", "downscale_depth", "downscale_image", "bottom_crop_offsets",
           "split_consecutive", "layout_error", "ON_BAD_FRAME", "find_bad_frames", "good_runs", "assign_skipped",
           "warn_skipped", "sequences_from_runs"]

#: Values of ``load_sequences(..., on_bad_frame=)``.
ON_BAD_FRAME = ("error", "skip")

# Seed-stream salts: the binomial draw of VKITTI2 and the resampling use independent streams.
_SALT_BINOMIAL = 0
_SALT_RESAMPLE = 1
_SALT_PATTERN = 2
_SALT_THIN = 3
#: the mixed patterns of a VKITTI2 source: the pattern of a frame whose coin is < 0.5, and of the others
_MIXES = {"mix": ("scan", "binomial"), "scan_mix": ("scan", "scan_thinned")}


@dataclass(frozen=True, eq=False)
class FrameRecord:
    """Where one frame's data lives.

    Attributes:
        frame: frame id (KITTI/VKITTI2: the file number; VOID: the index in the sequence's split list).
        image: RGB file.
        sparse: sparse-depth file, or None (derived from ``gt`` at read time: VKITTI2).
        gt: ground-truth depth file, or None (no ground truth: a zero map).
        K: ``(3,3)`` intrinsics of the full-resolution image, or a text file with 9 numbers read on access.
        pose: ``(4,4)`` camera-to-world pose, a 4x4 text file (VOID), or None (no pose).
        validity: validity-map file (VOID) or None.
        extra: kind-specific fields (e.g. the VKITTI2 scene used for seeding).
    """

    frame: int
    image: Path
    sparse: Path | None
    gt: Path | None
    K: np.ndarray | Path
    pose: np.ndarray | Path | None = None
    validity: Path | None = None
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class FrameOptions:
    """Per-frame processing options (see :func:`metacomp_lite.method.data.load_sequences`)."""

    crop: tuple[int, int] | None = None
    downscale: int = 1
    sparse_density: float | None = None
    resample_density: float | None = None
    sparse_seed: int = 0
    #: how a sparse map is drawn from the ground truth (VKITTI2): "binomial" (the paper's), "scan" (LiDAR-like),
    #: "mix" (each frame one of the two, by a seeded coin), "scan_thinned" (a denser scan thinned at random) or
    #: "scan_mix" (each frame "scan" or "scan_thinned"); with sparse files on disk (KITTI, VOID): "binomial" reads
    #: them, "mix" makes each frame the file's map or a binomial ``sparse_density`` of its ground truth
    sparse_pattern: str = "binomial"
    #: "scan_thinned" / "scan_mix": the fraction of the pixels the scanner aims at before the thinning
    scan_density: float = SCAN_THINNED_FROM


def bottom_crop_offsets(height: int, width: int, crop: tuple[int, int], path) -> tuple[int, int]:
    """``(top, left)`` of a bottom crop of ``crop = (H, W)``, horizontally centred (left = (W0 - W) // 2)."""
    ch, cw = crop
    if ch > height or cw > width:
        raise ValueError(f"{path}: crop {ch}x{cw} (HxW) is larger than the image, which is {height}x{width}")
    return height - ch, (width - cw) // 2


def downscale_image(image: np.ndarray, f: int) -> np.ndarray:
    """Area-average an ``(H,W,C)`` image by an integer factor ``f`` (``cv2.INTER_AREA`` = exact block mean)."""
    h, w = image.shape[:2]
    return cv2.resize(image, (w // f, h // f), interpolation=cv2.INTER_AREA)


def downscale_depth(depth: np.ndarray, f: int) -> np.ndarray:
    """Downscale an ``(H,W)`` depth map by an integer factor: per f x f block the smallest positive depth.

    Taking the nearest measurement (not the mean) keeps every output depth an actual measured depth -- no fake
    depth between a foreground object and the background -- and keeps a block with any measurement valid.

    Args:
        depth: ``(H,W)`` metres, 0 = none; H and W divisible by ``f``.
        f: integer factor >= 1.

    Returns:
        ``(H/f, W/f)`` float32, 0 where the block has no measurement.
    """
    if f == 1:
        return depth
    h, w = depth.shape
    blocks = np.where(depth > 0, depth, np.inf).reshape(h // f, f, w // f, f)
    out = blocks.min(axis=(1, 3))
    out[~np.isfinite(out)] = 0.0
    return out.astype(np.float32)


def split_consecutive(ids: list[int], step: int = 1) -> list[list[int]]:
    """Split sorted ids into runs where consecutive ids differ by exactly ``step``."""
    runs: list[list[int]] = []
    for i in ids:
        if runs and i - runs[-1][-1] == step:
            runs[-1].append(i)
        else:
            runs.append([i])
    return runs


def seed_for(sparse_seed: int, key: str, frame: int, salt: int) -> np.random.Generator:
    """A numpy generator determined by ``(sparse_seed, key, frame, salt)`` only (key hashed with CRC-32)."""
    entropy = [int(sparse_seed) & 0xFFFFFFFF, zlib.crc32(key.encode("utf-8")), int(frame) & 0xFFFFFFFF, salt]
    return np.random.default_rng(np.random.SeedSequence(entropy))


def layout_error(root: Path, kind: str, expected: list[str], hint: str = "") -> ValueError:
    """A ``ValueError`` saying which layout was expected under ``root`` and what was found there."""
    if root.is_dir():
        found = sorted(p.name + ("/" if p.is_dir() else "") for p in root.iterdir())
        found_txt = ", ".join(found[:12]) + (f", ... ({len(found)} entries)" if len(found) > 12 else "")
    elif root.exists():
        found_txt = "a file, not a folder"
    else:
        found_txt = "nothing (the folder does not exist)"
    guess = _guess_layout(root)
    guess_txt = f" This looks like a {guess!r} root: use load_sequences({guess!r}, ...)." if guess and guess != kind \
        else ""
    return ValueError(f"{root}: not a {kind!r} root. Expected the top-level folders {expected} "
                      f"(docs/data_layouts.md); found: {found_txt or 'an empty folder'}.{guess_txt}{hint}")


def _guess_layout(root: Path) -> str | None:
    if not root.is_dir():
        return None
    names = {p.name for p in root.iterdir()}
    if {"data_depth_velodyne", "depth_selection"} & names:
        return "kitti"
    if any(n.startswith("vkitti_2.0.3_") for n in names):
        return "vkitti2"
    if any(n.startswith("void_") for n in names) or {"data", "train_image.txt", "test_image.txt"} & names:
        return "void"
    return None


def find_bad_frames(records: list[FrameRecord], options: FrameOptions,
                    read_depths: Callable[[FrameRecord], tuple[np.ndarray | None, np.ndarray | None]], *, name: str,
                    kind: str, seed_key: str | None = None, has_pose: bool = False) -> dict[int, str]:
    """Read every frame once and report the ones whose files are unreadable (``on_bad_frame="skip"``).

    A frame is bad when reading it raises :class:`~metacomp_lite.method.data.io.BadFileError` (truncated or corrupt
    image, 8-bit depth, size mismatch, non-finite pose, ...) or ``FileNotFoundError``. Any other error (e.g. a
    crop larger than the image: a configuration error, the same for every frame) propagates.

    Args:
        records: the frames of one sequence, in order.
        options, read_depths, name, kind, seed_key, has_pose: as for :class:`Sequence`.

    Returns:
        ``{frame id: error message}`` of the bad frames (empty when all read).
    """
    probe = Sequence(name, kind, records, options, read_depths, seed_key=seed_key, has_pose=has_pose)
    bad: dict[int, str] = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the real sequence warns when it is read
        for i, rec in enumerate(records):
            try:
                probe.load(i)
            except (BadFileError, FileNotFoundError) as err:
                bad[rec.frame] = str(err)
    return bad


def good_runs(runs: list[list[int]], bad: set[int] | dict[int, str]) -> list[list[int]]:
    """Cut each run of consecutive frame positions at its bad frames (a bad frame acts like a gap).

    Args:
        runs: lists of ids, each a run of consecutive integers (e.g. from :func:`split_consecutive`).
        bad: ids to drop.

    Returns:
        The non-empty runs of good ids, in order.
    """
    out: list[list[int]] = []
    for run in runs:
        cur: list[int] = []
        for i in run:
            if i in bad:
                if cur:
                    out.append(cur)
                cur = []
            else:
                cur.append(i)
        if cur:
            out.append(cur)
    return out


def assign_skipped(runs: list[list[int]], bad: dict[int, str]) -> list[list[tuple[int, str]]]:
    """Which run "owns" each dropped frame, so that summing ``len(seq.skipped)`` over the parts counts each once.

    A dropped frame belongs to the last run that starts before it (the part it interrupts or ends); dropped
    frames before the first run belong to the first run.

    Returns:
        One list of ``(frame id, error message)`` per run.
    """
    owned: list[list[tuple[int, str]]] = [[] for _ in runs]
    if not runs:
        return owned
    for f in sorted(bad):
        k = max([j for j, r in enumerate(runs) if r[0] < f], default=0)
        owned[k].append((f, bad[f]))
    return owned


def warn_skipped(name: str, bad: dict[int, str], n_total: int) -> None:
    """One ``RuntimeWarning`` per sequence with dropped frames, naming the first file and the count."""
    if not bad:
        return
    first = min(bad)
    warnings.warn(f"{name}: skipped {len(bad)} of {n_total} frame(s) with unreadable files (on_bad_frame='skip'); "
                  f"first: frame {first}: {bad[first]}", RuntimeWarning, stacklevel=4)


def sequences_from_runs(base: str, kind: str, records: dict[int, "FrameRecord"], runs: list[list[int]],
                        bad: dict[int, str], *, options: "FrameOptions",
                        read_depths: Callable[["FrameRecord"], tuple[np.ndarray | None, np.ndarray | None]],
                        skip: bool, n_total: int, sequences: set[str] | None, max_frames: int | None,
                        meta: Callable[[list["FrameRecord"]], dict[str, Any]], seed_key: str | None = None,
                        has_pose: bool = False) -> list["Sequence"]:
    """The readers' shared tail: bad frames -> good runs -> owned skips -> ``<base>_part<k>`` names -> Sequences.

    Args:
        base: the video's name (a drive, scene/condition or VOID sequence); parts are ``<base>_part<k>``
            when bad frames or gaps cut it into several runs.
        kind: ``"kitti"``, ``"vkitti2"`` or ``"void"``.
        records: frame id -> :class:`FrameRecord` of every frame whose files were found.
        runs: the video's runs of frame ids before bad frames are removed (consecutive numbers, or VOID's time
            gaps); ``bad`` ids (missing files found by the reader) may be in them.
        bad: frame id -> error of the frames already known to be unreadable; with ``skip`` every frame of
            ``records`` is read once here and the unreadable ones are added (:func:`find_bad_frames`), with one
            warning per video (:func:`warn_skipped`; ``n_total`` frames in all).
        sequences: the names asked for (None: all); a part is kept if its own name or ``base`` is asked for.
        max_frames: the first frames of each part (None: all).
        meta: the part's records -> its ``Sequence.meta``.

    Returns:
        one :class:`Sequence` per run, each owning the dropped frames of :func:`assign_skipped`.
    """
    if skip:
        bad.update(find_bad_frames(list(records.values()), options, read_depths, name=base, kind=kind,
                                   seed_key=seed_key, has_pose=has_pose))
        warn_skipped(base, bad, n_total)
    good = good_runs(runs, bad)
    owned = assign_skipped(good, bad)
    out = []
    for k, run in enumerate(good):
        name = base if len(good) == 1 else f"{base}_part{k}"
        if sequences is not None and name not in sequences and base not in sequences:
            continue
        recs = [records[i] for i in run[:max_frames]]
        out.append(Sequence(name, kind, recs, options, read_depths, seed_key=seed_key, has_pose=has_pose,
                            skipped=owned[k], meta=meta(recs)))
    return out


class Sequence:
    """One video: ``len(seq)`` frames, read lazily; ``seq[i]`` is a dict of tensors.

    Item keys: ``image`` (3,H,W) float32 RGB in [0, 1]; ``sparse`` and ``gt`` (1,H,W) float32 metres (0 = none;
    ``gt`` all zero when the dataset has no ground truth for the frame); ``K`` (3,3) float32; ``pose`` (4,4)
    float32 camera-to-world (only for datasets with poses: vkitti2, void); ``video`` (str, the sequence name);
    ``frame`` (int frame id).

    Attributes:
        name: unique sequence name (the ``video`` of its items).
        kind: ``"kitti"``, ``"vkitti2"`` or ``"void"``.
        frame_ids: the frame id of each index.
        records: the :class:`FrameRecord` of each index.
        options: the :class:`FrameOptions` applied to every frame.
        seed_key: the string that (with the frame id) seeds this sequence's sparse draws.
        meta: kind-specific information (date, drive, scene, condition, timestamps...).
        skipped: ``(frame id, error message)`` of the frames dropped by ``on_bad_frame="skip"`` that this part
            owns (see :func:`assign_skipped`; ``len(seq.skipped)`` is the count, empty by default).
    """

    def __init__(self, name: str, kind: str, records: list[FrameRecord], options: FrameOptions,
                 read_depths: Callable[[FrameRecord], tuple[np.ndarray | None, np.ndarray | None]], *,
                 seed_key: str | None = None, has_pose: bool = False, meta: dict[str, Any] | None = None,
                 skipped: list[tuple[int, str]] | None = None):
        self.name = name
        self.kind = kind
        self.records = list(records)
        self.options = options
        self.seed_key = seed_key or name
        self.has_pose = has_pose
        self.meta = dict(meta or {})
        self.skipped = list(skipped or [])
        self._read_depths = read_depths

    @property
    def frame_ids(self) -> list[int]:
        return [r.frame for r in self.records]

    def __len__(self) -> int:
        return len(self.records)

    def __repr__(self) -> str:
        return f"Sequence(name={self.name!r}, kind={self.kind!r}, frames={len(self)})"

    def __getitem__(self, i: int) -> dict[str, Any]:
        return self.load(i)

    def _record(self, i: int) -> FrameRecord:
        n = len(self.records)
        if not isinstance(i, (int, np.integer)):
            raise TypeError(f"{self.name}: frame index must be an int, got {type(i).__name__}")
        if not -n <= i < n:
            raise IndexError(f"{self.name}: frame index {i} out of range for {n} frames")
        return self.records[int(i) % n]

    def load(self, i: int, keys: tuple[str, ...] | None = None) -> dict[str, Any]:
        """Read and process frame ``i``.

        Args:
            i: index in ``[-len, len)``.
            keys: subset of ``("image", "sparse", "gt", "pose")`` to produce (default: all); ``K``, ``video`` and
                ``frame`` are always there. Asking only for ``image`` skips the depth files.

        Returns:
            The item dict described in the class docstring.
        """
        rec = self._record(i)
        want = set(keys) if keys is not None else {"image", "sparse", "gt", "pose"}
        opt = self.options
        image = read_rgb(rec.image)
        h0, w0 = image.shape[:2]
        K = rec.K if isinstance(rec.K, np.ndarray) else load_matrix_txt(rec.K, (3, 3), what="intrinsics")
        K = np.asarray(K, dtype=np.float64)

        sparse = gt = None
        if want & {"sparse", "gt"}:
            sparse, gt = self._read_depths(rec)
            for arr, path, what in ((sparse, rec.sparse, "sparse depth"), (gt, rec.gt, "ground truth")):
                if arr is not None:
                    check_same_size(image.shape, rec.image, arr.shape, path, what)
            if gt is None:
                gt = np.zeros((h0, w0), dtype=np.float32)

        if opt.crop is not None:
            top, left = bottom_crop_offsets(h0, w0, opt.crop, rec.image)
            ch, cw = opt.crop
            image = image[top:top + ch, left:left + cw]
            sparse = None if sparse is None else sparse[top:top + ch, left:left + cw]
            gt = None if gt is None else gt[top:top + ch, left:left + cw]
            K = crop_intrinsics(K, top, left)
        f = opt.downscale
        if f > 1:
            h, w = image.shape[:2]
            if h % f or w % f:
                raise ValueError(f"{rec.image}: downscale={f} needs the (cropped) image size to be divisible by "
                                 f"{f}, but it is {h}x{w}; choose crop=(H, W) with multiples of {f}")
            image = downscale_image(image, f)
            sparse = None if sparse is None else downscale_depth(sparse, f)
            gt = None if gt is None else downscale_depth(gt, f)
            K = resize_intrinsics(K, 1.0 / f, 1.0 / f)

        item: dict[str, Any] = {}
        if "image" in want:
            item["image"] = torch.from_numpy(np.ascontiguousarray(image.transpose(2, 0, 1))).float()
        if want & {"sparse", "gt"}:
            if sparse is None:  # derived from the ground truth (VKITTI2)
                if opt.sparse_density is None:
                    raise ValueError(f"{self.name}: this dataset has no sparse input files; pass sparse_density")
                pattern = opt.sparse_pattern
                if pattern in _MIXES:  # each frame one of two, by a fair coin of (seed, video, frame)
                    coin = seed_for(opt.sparse_seed, self.seed_key, rec.frame, _SALT_PATTERN).random()
                    pattern = _MIXES[pattern][coin >= 0.5]
                if pattern == "scan":  # deterministic: the scanner's beams on this frame's depth
                    sparse = scan_sparsify(gt, K, target_density=opt.sparse_density)
                elif pattern == "scan_thinned":  # a denser scan, thinned at random: rings with gaps
                    rng = seed_for(opt.sparse_seed, self.seed_key, rec.frame, _SALT_THIN)
                    sparse = resample_to_density(scan_sparsify(gt, K, target_density=opt.scan_density),
                                                 opt.sparse_density, generator=rng,
                                                 on_excess="ignore").astype(np.float32)
                else:
                    rng = seed_for(opt.sparse_seed, self.seed_key, rec.frame, _SALT_BINOMIAL)
                    sparse = binomial_sparsify(gt, opt.sparse_density, generator=rng).astype(np.float32)
            elif opt.sparse_pattern == "mix" and (gt > 0).any():  # files on disk: the file's map or a binomial of gt
                coin = seed_for(opt.sparse_seed, self.seed_key, rec.frame, _SALT_PATTERN).random()
                if coin >= 0.5:
                    rng = seed_for(opt.sparse_seed, self.seed_key, rec.frame, _SALT_BINOMIAL)
                    sparse = binomial_sparsify(gt, opt.sparse_density, generator=rng).astype(np.float32)
            if opt.resample_density is not None:
                rng = seed_for(opt.sparse_seed, self.seed_key, rec.frame, _SALT_RESAMPLE)
                if not getattr(self, "_warned_excess", False) and float((sparse > 0).mean()) < opt.resample_density:
                    self._warned_excess = True  # once per sequence, not once per frame
                    warnings.warn(f"{self.name}: resample_density={opt.resample_density:.4%} exceeds the density of "
                                  f"its sparse maps (frame {rec.frame}: {float((sparse > 0).mean()):.4%}); points "
                                  "cannot be added, so such frames keep all their points", RuntimeWarning,
                                  stacklevel=2)
                sparse = resample_to_density(sparse, opt.resample_density, generator=rng,
                                             on_excess="ignore").astype(np.float32)
            if "sparse" in want:
                item["sparse"] = torch.from_numpy(np.ascontiguousarray(sparse, dtype=np.float32))[None]
            if "gt" in want:
                item["gt"] = torch.from_numpy(np.ascontiguousarray(gt, dtype=np.float32))[None]
        item["K"] = torch.from_numpy(np.asarray(K, dtype=np.float32))
        if self.has_pose and "pose" in want and rec.pose is not None:
            pose = rec.pose if isinstance(rec.pose, np.ndarray) else load_pose_txt(rec.pose)
            item["pose"] = torch.from_numpy(np.asarray(pose, dtype=np.float32))
        item["video"] = self.name
        item["frame"] = int(rec.frame)
        return item

    def paths(self, i: int) -> dict[str, Path | None]:
        """The files behind frame ``i`` (for error messages and debugging)."""
        rec = self._record(i)
        return {"image": rec.image, "sparse": rec.sparse, "gt": rec.gt, "validity": rec.validity,
                "K": rec.K if isinstance(rec.K, Path) else None,
                "pose": rec.pose if isinstance(rec.pose, Path) else None}
