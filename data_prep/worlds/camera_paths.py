"""Road curves and camera paths (camera-to-world poses, OpenCV axes, world y down).

A pose is the 4x4 camera-to-world matrix ``[R | c]``: columns of R are the camera's x (right), y (down)
and z (forward) axes in world coordinates and c is the camera centre.
"""

from __future__ import annotations

import numpy as np

from .scene import rot_y


def rot_x(angle):
    """Rotation about the x axis; a positive angle turns the forward axis +z towards -y (up)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_z(angle):
    """Rotation about the z (optical) axis (roll)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def pose_matrix(R: np.ndarray, centre) -> np.ndarray:
    """4x4 camera-to-world matrix from a rotation and a camera centre (metres)."""
    P = np.eye(4)
    P[:3, :3] = R
    P[:3, 3] = centre
    return P


def smooth_signal(rng: np.random.Generator, n: int, *, min_period: float, max_period: float,
                  components: int = 3) -> np.ndarray:
    """A smooth deterministic signal in [-1, 1]: a normalised sum of random sinusoids.

    Args:
        rng: random generator.
        n: number of samples (frames).
        min_period, max_period: range of the component periods (samples).
        components: number of sinusoids.

    Returns:
        (n,) float64.
    """
    t = np.arange(n, dtype=np.float64)
    periods = rng.uniform(min_period, max_period, components)
    phases = rng.uniform(0, 2 * np.pi, components)
    amps = rng.uniform(0.5, 1.0, components)
    sig = (amps[:, None] * np.sin(2 * np.pi * t[None, :] / periods[:, None] + phases[:, None])).sum(0)
    return sig / amps.sum()


class RoadCurve:
    """A smooth planar road centreline ``(x(s), z(s))`` parametrised by arc length s (metres).

    The heading ``psi(s)`` (angle of the forward direction ``(sin psi, 0, cos psi)``) is a sum of a few
    sinusoids whose curvature stays below ``max_curvature``.

    Args:
        rng: random generator.
        s_min, s_max: arc-length range to tabulate (metres).
        max_curvature: bound on |d psi / ds| (1/m), e.g. 1/150 for gentle curves.
        step: tabulation step (metres).
    """

    def __init__(self, rng: np.random.Generator, s_min: float, s_max: float, *,
                 max_curvature: float = 1.0 / 150.0, step: float = 0.5):
        self.step = float(step)
        self.s = np.arange(s_min, s_max + step, step, dtype=np.float64)
        periods = rng.uniform(150.0, 600.0, 3)
        phases = rng.uniform(0, 2 * np.pi, 3)
        weights = rng.uniform(0.3, 1.0, 3)
        # curvature k(s) = sum w_i cos(...) scaled so that sum |w_i| = max_curvature
        weights = weights / weights.sum() * max_curvature
        amps = weights * periods / (2 * np.pi)
        self.heading = (amps[:, None] * np.sin(2 * np.pi * self.s[None, :] / periods[:, None]
                                                 + phases[:, None])).sum(0)
        self.heading -= np.interp(0.0, self.s, self.heading)
        fx, fz = np.sin(self.heading), np.cos(self.heading)
        x = np.concatenate([[0.0], np.cumsum(0.5 * (fx[1:] + fx[:-1]) * step)])
        z = np.concatenate([[0.0], np.cumsum(0.5 * (fz[1:] + fz[:-1]) * step)])
        self.x = x - np.interp(0.0, self.s, x)
        self.z = z - np.interp(0.0, self.s, z)
        self._tree = None  # KD-tree of the samples, built on first use of the fallback

    def at(self, s):
        """Centre point and heading at arc length s.

        Returns:
            (x, z, psi) arrays of s's shape.
        """
        s = np.asarray(s, np.float64)
        return (np.interp(s, self.s, self.x), np.interp(s, self.s, self.z),
                np.interp(s, self.s, self.heading))

    def frame(self, s, d):
        """World (x, z) of the point at arc length s and signed lateral offset d (right positive)."""
        x, z, psi = self.at(s)
        return x + d * np.cos(psi), z - d * np.sin(psi), psi

    def road_coords(self, x, z, s_guess=None, iterations: int = 3):
        """(s, d) road coordinates of world ground points (arrays of one shape).

        Args:
            x, z: world coordinates (metres).
            s_guess: optional initial arc lengths (e.g. the camera's s plus the distance along its
                forward axis); then ``iterations`` Newton steps of the projection onto the centreline
                are used (converges for |d| below the curvature radius). Without it the nearest
                tabulated sample (KD-tree) is refined on its tangent.
            iterations: Newton steps.
        """
        x = np.asarray(x, np.float64)
        z = np.asarray(z, np.float64)
        if s_guess is not None:
            s = np.broadcast_to(np.asarray(s_guess, np.float64), x.shape).copy()
            for _ in range(iterations):
                cx, cz, psi = self.at(s)
                ex, ez = x - cx, z - cz
                sp, cp = np.sin(psi), np.cos(psi)
                s = s + ex * sp + ez * cp
            return s, ex * cp - ez * sp
        if self._tree is None:
            from scipy.spatial import cKDTree

            self._tree = cKDTree(np.stack([self.x, self.z], axis=1))
        _, i = self._tree.query(np.stack([x.ravel(), z.ravel()], axis=1))
        px, pz, psi = self.x[i], self.z[i], self.heading[i]
        ex, ez = x.ravel() - px, z.ravel() - pz
        s = self.s[i] + ex * np.sin(psi) + ez * np.cos(psi)
        d = ex * np.cos(psi) - ez * np.sin(psi)
        return s.reshape(x.shape), d.reshape(x.shape)


def driving_path(rng: np.random.Generator, road: RoadCurve, n_frames: int, *, height: float,
                 lane_offset: float, speed_range=(0.3, 1.5), yaw_wobble_deg: float = 1.0,
                 pitch_jitter_deg: float = 0.15, s0: float = 0.0):
    """Camera poses of a car driving along a road.

    Args:
        rng: random generator.
        road: the road curve.
        n_frames: number of frames.
        height: camera height above the ground (metres).
        lane_offset: lateral offset of the camera from the centreline (metres, right positive).
        speed_range: (min, max) metres per frame; the speed varies smoothly inside it.
        yaw_wobble_deg: amplitude of a slow heading wobble around the road heading (degrees).
        pitch_jitter_deg: amplitude of a small smooth pitch oscillation (degrees).
        s0: arc length of the first frame.

    Returns:
        poses (n, 4, 4) camera-to-world float64, and s (n,) arc length of each frame.
    """
    lo, hi = speed_range
    # each drive uses a sub-range of speeds, so drives differ; the speed never leaves [lo, hi]
    centre = rng.uniform(lo + 0.25 * (hi - lo), hi - 0.25 * (hi - lo))
    amp = min(centre - lo, hi - centre)
    speed = centre + amp * smooth_signal(rng, n_frames, min_period=40, max_period=160)
    s = s0 + np.concatenate([[0.0], np.cumsum(speed[:-1])])
    wob = np.deg2rad(yaw_wobble_deg) * smooth_signal(rng, n_frames, min_period=60, max_period=200)
    pit = np.deg2rad(pitch_jitter_deg) * smooth_signal(rng, n_frames, min_period=8, max_period=30)
    lat = lane_offset + 0.25 * smooth_signal(rng, n_frames, min_period=80, max_period=250)
    x, z, psi = road.frame(s, lat)
    poses = np.stack([pose_matrix(rot_y(psi[k] + wob[k]) @ rot_x(pit[k]), (x[k], -height, z[k]))
                      for k in range(n_frames)])
    return poses, s


def handheld_path(rng: np.random.Generator, n_frames: int, *, centre, yaw0: float,
                  pitch0_deg: float = -12.0, step_range=(0.01, 0.03), pan_deg: float = 25.0,
                  jitter_deg: float = 0.4):
    """Hand-held camera motion: smooth small translations and rotation jitter around a start pose.

    Args:
        rng: random generator.
        n_frames: number of frames.
        centre: (3,) mean camera centre (world, metres).
        yaw0: mean heading (radians).
        pitch0_deg: mean pitch (degrees, negative = looking down).
        step_range: (min, max) translation per frame (metres); the mean speed is drawn in it.
        pan_deg: amplitude of a slow pan around ``yaw0`` (degrees).
        jitter_deg: amplitude of the fast rotation jitter (degrees).

    Returns:
        (n, 4, 4) camera-to-world poses.
    """
    t = np.arange(n_frames, dtype=np.float64)
    step = rng.uniform(*step_range)
    disp = np.zeros((n_frames, 3))
    for ax, scale in ((0, 1.0), (1, 0.35), (2, 0.7)):
        periods = rng.uniform(80.0, 240.0, 2)
        phases = rng.uniform(0, 2 * np.pi, 2)
        # amplitude A with period P moves at about 2*pi*A/P per frame
        amps = step * periods / (2 * np.pi) * scale / np.sqrt(2.0)
        disp[:, ax] = (amps[:, None] * np.sin(2 * np.pi * t[None] / periods[:, None]
                                                 + phases[:, None])).sum(0)
    disp -= disp[0]
    yaw = yaw0 + np.deg2rad(pan_deg) * smooth_signal(rng, n_frames, min_period=150, max_period=400)
    yaw += np.deg2rad(jitter_deg) * smooth_signal(rng, n_frames, min_period=4, max_period=15)
    pitch = np.deg2rad(pitch0_deg) + np.deg2rad(5.0) * smooth_signal(rng, n_frames, min_period=120,
                                                                        max_period=300)
    pitch += np.deg2rad(jitter_deg) * smooth_signal(rng, n_frames, min_period=4, max_period=15)
    roll = np.deg2rad(1.0) * smooth_signal(rng, n_frames, min_period=30, max_period=120)
    c = np.asarray(centre, np.float64)
    return np.stack([pose_matrix(rot_y(yaw[k]) @ rot_x(pitch[k]) @ rot_z(roll[k]), c + disp[k])
                     for k in range(n_frames)])
