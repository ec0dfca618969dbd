"""Lambertian shading, sky, and the six VKITTI2-like conditions.

Shading is view-independent (Lambert: ``albedo * (ambient * hemisphere + sun * max(0, n . l))``), so a
surface point has the same colour in every frame of a static scene and condition; the conditions change
only the light (and add fog / rain effects in image space), never the geometry.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from metacomp_lite.method.defaults import CONDITIONS as CONDITION_NAMES  # the six names, defined once


@dataclass(frozen=True)
class Condition:
    """One lighting/weather condition.

    Attributes:
        name: folder name.
        sun_elevation_deg: sun elevation above the horizon (degrees).
        sun_azimuth_deg: sun azimuth added to the scene's base azimuth (degrees, from +z towards +x).
        sun_color: RGB irradiance of the sun.
        ambient: RGB ambient (sky) irradiance.
        sky_zenith, sky_horizon: sky colours.
        fog_color: colour the image converges to with distance (None: no fog).
        fog_density: extinction per metre of distance along the ray (``exp(-density * range)``).
        rain: add darkening, desaturation and streaks.
    """

    name: str
    sun_elevation_deg: float
    sun_azimuth_deg: float
    sun_color: tuple
    ambient: tuple
    sky_zenith: tuple
    sky_horizon: tuple
    fog_color: tuple | None = None
    fog_density: float = 0.0
    rain: bool = False


CONDITIONS = {
    "clone": Condition("clone", 50.0, 0.0, (0.80, 0.77, 0.70), (0.42, 0.45, 0.52),
                       (0.30, 0.50, 0.85), (0.70, 0.80, 0.92)),
    "fog": Condition("fog", 40.0, 0.0, (0.35, 0.35, 0.35), (0.65, 0.66, 0.68),
                     (0.78, 0.80, 0.82), (0.78, 0.80, 0.82), fog_color=(0.78, 0.80, 0.82),
                     fog_density=0.045),
    "morning": Condition("morning", 14.0, -70.0, (0.95, 0.80, 0.58), (0.38, 0.38, 0.46),
                         (0.45, 0.58, 0.82), (0.98, 0.85, 0.70)),
    "overcast": Condition("overcast", 60.0, 20.0, (0.18, 0.18, 0.18), (0.78, 0.79, 0.80),
                          (0.62, 0.64, 0.68), (0.78, 0.79, 0.81)),
    "rain": Condition("rain", 60.0, 20.0, (0.10, 0.10, 0.11), (0.55, 0.56, 0.60),
                      (0.38, 0.40, 0.44), (0.52, 0.54, 0.58), fog_color=(0.50, 0.52, 0.56),
                      fog_density=0.008, rain=True),
    "sunset": Condition("sunset", 6.0, 110.0, (1.00, 0.52, 0.25), (0.28, 0.22, 0.28),
                        (0.25, 0.22, 0.45), (0.98, 0.55, 0.30)),
}


def sun_vector(elevation_deg: float, azimuth_deg: float) -> np.ndarray:
    """Unit vector towards the sun in the world frame (y down).

    Args:
        elevation_deg: elevation above the horizon; azimuth_deg: from +z towards +x.
    """
    e, a = np.deg2rad(elevation_deg), np.deg2rad(azimuth_deg)
    return np.array([np.cos(e) * np.sin(a), -np.sin(e), np.cos(e) * np.cos(a)])


def irradiance(normal: np.ndarray, cond: Condition, base_azimuth_deg: float = 0.0) -> np.ndarray:
    """Lambertian irradiance of surfaces with unit world normals.

    Args:
        normal: (..., 3) unit normals (world, y down).
        cond: the condition.
        base_azimuth_deg: the scene's sun azimuth, to which the condition's azimuth is added.

    Returns:
        (..., 3) float32 RGB irradiance (albedo multiplies it).
    """
    sun = sun_vector(cond.sun_elevation_deg, cond.sun_azimuth_deg + base_azimuth_deg).astype(np.float32)
    ndl = np.clip(normal @ sun, 0.0, None)
    up = -normal[..., 1]
    hemi = 0.75 + 0.25 * up
    return (np.asarray(cond.ambient, np.float32) * hemi[..., None]
            + np.asarray(cond.sun_color, np.float32) * ndl[..., None]).astype(np.float32)


def sky_color(dirs_unit: np.ndarray, cond: Condition) -> np.ndarray:
    """Sky colour of unit world view directions (..., 3): horizon-to-zenith gradient."""
    elev = np.clip(-dirs_unit[..., 1], 0.0, 1.0)
    w = np.sqrt(elev)[..., None]
    zen = np.asarray(cond.sky_zenith, np.float32)
    hor = np.asarray(cond.sky_horizon, np.float32)
    return (hor + (zen - hor) * w).astype(np.float32)


def rain_streaks(rng: np.random.Generator, height: int, width: int, *, drops_per_pixel: float = 0.006,
                 length_frac: float = 0.12, angle_deg: float = 12.0) -> np.ndarray:
    """Image-space rain streaks (a new random pattern per frame).

    Args:
        rng: random generator (per frame).
        height, width: image size.
        drops_per_pixel: streak density.
        length_frac: streak length as a fraction of the image height.
        angle_deg: streak slant from the vertical.

    Returns:
        (H, W) float32 streak intensity in [0, 1].
    """
    n = max(1, int(round(drops_per_pixel * height * width)))
    seeds = np.zeros((height, width), np.float32)
    seeds[rng.integers(0, height, n), rng.integers(0, width, n)] = rng.uniform(0.5, 1.0, n)
    L = max(3, int(round(length_frac * height)) | 1)
    k = np.zeros((L, L), np.float32)
    c = L // 2
    a = np.deg2rad(angle_deg)
    for i in range(L):
        r = i - c
        k[i, int(np.clip(round(c + r * np.tan(a)), 0, L - 1))] = 1.0
    streak = cv2.filter2D(seeds, -1, k, borderType=cv2.BORDER_CONSTANT)
    return np.clip(streak, 0.0, 1.0)


def render_condition(albedo: np.ndarray, normal: np.ndarray, sky: np.ndarray, ray_range: np.ndarray,
                     dirs_unit: np.ndarray, cond: Condition, *, base_azimuth_deg: float = 0.0,
                     rng: np.random.Generator | None = None) -> np.ndarray:
    """Shade one frame under one condition (geometry and albedo are shared by all conditions).

    Args:
        albedo: (H, W, 3) albedo (anything at sky pixels).
        normal: (H, W, 3) unit world normals.
        sky: (H, W) bool, pixels whose ray hit nothing.
        ray_range: (H, W) distance along the ray to the hit (metres; inf at sky).
        dirs_unit: (H, W, 3) unit world view directions.
        cond: the condition.
        base_azimuth_deg: the scene's sun azimuth.
        rng: random generator for the rain streaks (required when ``cond.rain``).

    Returns:
        (H, W, 3) float32 RGB in [0, 1].
    """
    img = albedo * irradiance(normal, cond, base_azimuth_deg)
    if sky.any():
        img = np.where(sky[..., None], sky_color(dirs_unit, cond), img)
    if cond.fog_color is not None and cond.fog_density > 0:
        with np.errstate(over="ignore"):
            trans = np.exp(-cond.fog_density * np.where(sky, np.inf, ray_range)).astype(np.float32)
        img = img * trans[..., None] + np.asarray(cond.fog_color, np.float32) * (1.0 - trans[..., None])
    if cond.rain:
        if rng is None:
            raise ValueError("render_condition: the rain condition needs an rng for its streaks")
        grey = img.mean(axis=2, keepdims=True)
        img = 0.85 * (0.7 * img + 0.3 * grey)
        img = cv2.GaussianBlur(img, (0, 0), 0.5)
        st = rain_streaks(rng, img.shape[0], img.shape[1])
        img = img + 0.35 * st[..., None] * (0.85 - img)
    return np.clip(img, 0.0, 1.0).astype(np.float32)
