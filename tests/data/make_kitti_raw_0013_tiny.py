"""Cut the tiny three-frame fixture ``tests/data/kitti_raw_0013_tiny/`` from the shared KITTI raw drive 0013.

Run once from the repository root, with the shared data beside the clone::

    python tests/data/make_kitti_raw_0013_tiny.py ../shared/data/kitti_raw_0013

It keeps frames 0-2 with every calibration, OXTS and timestamp file unchanged (the timestamp files cut to their
first three lines); the images are stored downscaled by 6 as JPEG (``image_small/``) and every 5th point of each
scan, in scan order, as float16 (``points_f16/``). ``tests/fixtures.py::kitti_raw_0013_tiny`` expands it into a
KITTI raw tree at test time (images back to 1242x375, points to float32 ``.bin``).
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import cv2
import numpy as np

DATE, DRIVE, FRAMES, POINT_STEP, IMAGE_FACTOR = "2011_09_26", "2011_09_26_drive_0013_sync", (0, 1, 2), 5, 6


def main(src_root: str) -> None:
    src = Path(src_root) / DATE
    out = Path(__file__).resolve().parent / "kitti_raw_0013_tiny" / DATE
    drive_src, drive_out = src / DRIVE, out / DRIVE
    for name in ("calib_cam_to_cam.txt", "calib_velo_to_cam.txt", "calib_imu_to_velo.txt"):
        out.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src / name, out / name)
    for sub, files in (("oxts", ["timestamps.txt"]), ("image_02", ["timestamps.txt"]),
                       ("velodyne_points", ["timestamps.txt", "timestamps_start.txt", "timestamps_end.txt"])):
        (drive_out / sub).mkdir(parents=True, exist_ok=True)
        for name in files:
            lines = (drive_src / sub / name).read_text().splitlines()[:len(FRAMES)]
            (drive_out / sub / name).write_text("\n".join(lines) + "\n")
    shutil.copyfile(drive_src / "oxts" / "dataformat.txt", drive_out / "oxts" / "dataformat.txt")
    for sub in ("oxts/data", "image_02/image_small", "velodyne_points/points_f16"):
        (drive_out / sub).mkdir(parents=True, exist_ok=True)
    for fid in FRAMES:
        name = f"{fid:010d}"
        shutil.copyfile(drive_src / "oxts" / "data" / f"{name}.txt", drive_out / "oxts" / "data" / f"{name}.txt")
        img = cv2.imread(str(drive_src / "image_02" / "data" / f"{name}.png"), cv2.IMREAD_COLOR)
        small = cv2.resize(img, (img.shape[1] // IMAGE_FACTOR, img.shape[0] // IMAGE_FACTOR),
                           interpolation=cv2.INTER_AREA)
        cv2.imwrite(str(drive_out / "image_02" / "image_small" / f"{name}.jpg"), small, [cv2.IMWRITE_JPEG_QUALITY, 90])
        pts = np.fromfile(drive_src / "velodyne_points" / "data" / f"{name}.bin", dtype=np.float32).reshape(-1, 4)
        np.save(drive_out / "velodyne_points" / "points_f16" / f"{name}.npy", pts[::POINT_STEP].astype(np.float16))


if __name__ == "__main__":
    main(sys.argv[1])
