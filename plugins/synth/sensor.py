"""Sensor profiles and the measurement model: what a depth sensor returns for the surfaces the
ray caster found, and the intensity image its camera records.

Physics per pixel (all vectorised): depth noise growing with distance (structured light:
sigma = k z^2; consumer RGB-D: sigma ~ 1 % of z, spatially correlated); no depth where the
projector (offset from the camera by a baseline) cannot light the surface (shadows); dropouts
at grazing angles, on dark surfaces (weak signal), near specular highlights and on transparent
materials; mixed ("flying") pixels at depth edges; consumer sensors also smooth depth across
edges and leave holes there, and their colour image is slightly misregistered. Intensity is
albedo x (ambient + projector light with shading, distance fall-off and shadows) with read
and shot noise. Lengths in metres, angles in degrees; rays in the pallet (world) frame.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from framework.geometry import masked_box_filter
from framework.types import Camera
from plugins.synth.textures import gaussian_field


class SensorProfile(BaseModel):
    """One kind of sensor: optics, working range and error model."""

    model_config = ConfigDict(extra="forbid", frozen=True, use_attribute_docstrings=True)

    name: str
    """Profile name (written to capture.json ``sensor``)."""
    description: str = ""
    """Free text."""
    resolutions_px: tuple[tuple[int, int], ...]
    """Possible image sizes [width, height]; a scene picks one."""
    focal_px: tuple[float, ...]
    """Focal length in pixels for each resolution (square pixels, centred principal point)."""
    distance_range_m: tuple[float, float]
    """Camera height above the highest item top drawn for random scenes."""
    max_tilt_deg: float = Field(ge=0.0, le=10.0)
    """Largest camera tilt from straight down drawn for random scenes."""
    max_range_m: float = Field(gt=0.0)
    """No depth beyond this distance along z."""
    baseline_m: float = Field(ge=0.0, le=1.0)
    """Offset of the projector (or emitter / second camera) from the camera along camera x."""
    noise_k_per_m: float = Field(ge=0.0)
    """Structured-light depth noise: sigma = k z^2."""
    noise_rel: float = Field(ge=0.0, le=0.1)
    """Depth noise proportional to distance: sigma = rel z."""
    noise_corr_px: float = Field(ge=0.0, le=64.0)
    """Correlation length of the correlated part of the depth noise."""
    noise_corr_share: float = Field(ge=0.0, le=1.0)
    """Share of the depth-noise variance that is spatially correlated."""
    grazing_limit_deg: float = Field(gt=30.0, le=90.0)
    """Incidence angle (camera or projector) beyond which nothing is measured."""
    grazing_ramp_deg: float = Field(gt=0.0, le=40.0)
    """Width of the angle band before the limit in which returns fade out."""
    min_signal: float = Field(gt=0.0, le=1.0)
    """Signal (albedo x irradiance) below which returns become unlikely (dark surfaces)."""
    specular_dropout: float = Field(ge=0.0, le=1.0)
    """Chance of losing a pixel at a full specular highlight on a mirror-like material."""
    depth_edge_m: float = Field(gt=0.0)
    """Depth step between neighbours that counts as a depth edge."""
    mixed_pixel_prob: float = Field(ge=0.0, le=1.0)
    """Chance that a pixel on a depth edge returns a blend of both sides."""
    edge_smooth_px: int = Field(ge=0, le=8)
    """Half-width of the depth smoothing across edges (consumer stereo); 0 = none."""
    edge_hole_prob: float = Field(ge=0.0, le=1.0)
    """Chance of a hole at a depth-edge pixel."""
    outlier_frac: float = Field(ge=0.0, le=0.01)
    """Fraction of isolated wrong depths (speckle)."""
    projector_light: bool
    """Intensity lit by the projector (structured light) rather than room light."""
    ambient: float = Field(ge=0.0, le=1.0)
    """Room-light share of the illumination."""
    intensity_noise: float = Field(ge=0.0, le=0.2)
    """Read-noise sigma of the intensity image (0..1 scale)."""
    misregistration_px: tuple[float, float] = (0.0, 0.0)
    """Range of the intensity-to-depth shift magnitude (consumer RGB-D)."""


SENSOR_PROFILES: dict[str, SensorProfile] = {p.name: p for p in (
    SensorProfile(
        name="structured_light",
        description="projector + two-camera structured-light head, 1280x1024, 2.4-3.2 m above the tops",
        resolutions_px=((1280, 1024),), focal_px=(2030.0,), distance_range_m=(2.4, 3.2), max_tilt_deg=3.0,
        max_range_m=5.0, baseline_m=0.25, noise_k_per_m=1.2e-4, noise_rel=0.0, noise_corr_px=6.0,
        noise_corr_share=0.3, grazing_limit_deg=78.0, grazing_ramp_deg=18.0, min_signal=0.12,
        specular_dropout=0.8, depth_edge_m=0.015, mixed_pixel_prob=0.35, edge_smooth_px=0, edge_hole_prob=0.1,
        outlier_frac=2e-5, projector_light=True, ambient=0.25, intensity_noise=0.01),
    SensorProfile(
        name="rgbd_consumer",
        description="RealSense/OAK-class RGB-D camera, 640x480 or 1280x720, 0.7-2 m above the tops",
        resolutions_px=((640, 480), (1280, 720)), focal_px=(580.0, 1000.0), distance_range_m=(0.7, 2.0),
        max_tilt_deg=3.0, max_range_m=4.0, baseline_m=0.05, noise_k_per_m=0.0, noise_rel=0.01,
        noise_corr_px=4.0, noise_corr_share=0.85, grazing_limit_deg=72.0, grazing_ramp_deg=20.0,
        min_signal=0.08, specular_dropout=0.9, depth_edge_m=0.02, mixed_pixel_prob=0.5, edge_smooth_px=2,
        edge_hole_prob=0.45, outlier_frac=1e-4, projector_light=False, ambient=0.8, intensity_noise=0.015,
        misregistration_px=(1.0, 2.0)),
    SensorProfile(
        name="ideal",
        description="a perfect depth camera at the structured-light head's place: every visible pixel measured "
                    "exactly (no noise, dropouts, shadows or mixed pixels), room-lit intensity without read noise; "
                    "to check the method apart from sensor effects",
        resolutions_px=((1280, 1024),), focal_px=(2030.0,), distance_range_m=(2.4, 3.2), max_tilt_deg=3.0,
        max_range_m=10.0, baseline_m=0.0, noise_k_per_m=0.0, noise_rel=0.0, noise_corr_px=0.0,
        noise_corr_share=0.0, grazing_limit_deg=89.9, grazing_ramp_deg=0.1, min_signal=1e-6,
        specular_dropout=0.0, depth_edge_m=0.015, mixed_pixel_prob=0.0, edge_smooth_px=0, edge_hole_prob=0.0,
        outlier_frac=0.0, projector_light=False, ambient=0.8, intensity_noise=0.0),
)}
"""Every sensor profile ``depal synth --sensor`` knows."""


def camera_for(profile: SensorProfile, resolution_px: tuple[int, int], scale: float) -> Camera:
    """Intrinsics for one of the profile's resolutions (or any size, focal scaled by width),
    resized by ``scale``; pixel centres at integer coordinates."""
    res = tuple(resolution_px)
    if res in profile.resolutions_px:
        f = profile.focal_px[profile.resolutions_px.index(res)]
    else:
        ref_w, _ = profile.resolutions_px[0]
        f = profile.focal_px[0] * res[0] / ref_w
    w, h = max(int(round(res[0] * scale)), 8), max(int(round(res[1] * scale)), 8)
    fs = f * w / res[0]
    return Camera(width=w, height=h, fx=fs, fy=fs, cx=(w - 1) / 2.0, cy=(h - 1) / 2.0)


@dataclass(frozen=True)
class Surfaces:
    """What each pixel's ray meets (world frame), as found by the renderer.

    Attributes
    ----------
    hit : (H, W) bool, the ray hit opaque geometry.
    t : (H, W) float32 ray parameter of the opaque hit; equals the camera z-depth (inf = none).
    normal : (H, W, 3) float32 unit normals facing the camera.
    albedo, return_prob, specular : (H, W) float32 material properties at the hit.
    film_front : (H, W) bool, a film lies in front of the opaque hit.
    film_return : (H, W) bool, that film returns light there (a measured patch).
    film_t : (H, W) float32; film_normal : (H, W, 3) float32.
    """

    hit: np.ndarray
    t: np.ndarray
    normal: np.ndarray
    albedo: np.ndarray
    return_prob: np.ndarray
    specular: np.ndarray
    film_front: np.ndarray
    film_return: np.ndarray
    film_t: np.ndarray
    film_normal: np.ndarray


BlockedFn = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""Takes an origin (3,) and (N, 3) segment vectors; returns (N,) bool: opaque geometry lies on
the segment from the origin to origin + vector."""


def _ramp(angle_deg: np.ndarray, limit: float, ramp: float) -> np.ndarray:
    return np.clip((limit - angle_deg) / ramp, 0.0, 1.0)


def _norm(v: np.ndarray) -> np.ndarray:
    return np.sqrt(np.einsum("...c,...c->...", v, v))


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("...c,...c->...", a, b)


def depth_edges(t: np.ndarray, hit: np.ndarray, step_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Pixels next to a depth step and the depth on the far side of their largest step.

    Parameters
    ----------
    t : (H, W) float32 depth (anything where not ``hit``).
    hit : (H, W) bool.
    step_m : minimal step.

    Returns
    -------
    edge : (H, W) bool; other : (H, W) float32 neighbour depth (meaningful where ``edge``).
    """
    tf = np.where(hit, t, np.float32(0.0)).astype(np.float32)
    best = np.zeros_like(tf)
    other = np.zeros_like(tf)
    for axis in (0, 1):
        for shift in (1, -1):
            nb = np.roll(tf, shift, axis=axis)
            nb_hit = np.roll(hit, shift, axis=axis)
            diff = np.where(nb_hit, np.abs(nb - tf), 0.0)
            if shift == 1:
                (diff[0] if axis == 0 else diff[:, 0])[...] = 0.0
            else:
                (diff[-1] if axis == 0 else diff[:, -1])[...] = 0.0
            take = diff > best
            best = np.where(take, diff, best)
            other = np.where(take, nb, other)
    return (best > step_m) & hit, other


def measure(profile: SensorProfile, rng: np.random.Generator, camera: Camera, world_from_camera: np.ndarray,
            surf: Surfaces, dirs: np.ndarray, blocked: BlockedFn) -> tuple[np.ndarray, np.ndarray]:
    """Simulate one capture.

    Parameters
    ----------
    dirs : (H, W, 3) float32 world ray directions (camera-frame z = 1) of the pixels.
    blocked : opaque-geometry segment test, for projector shadows.

    Returns
    -------
    points : (H, W, 3) float32 camera-frame metres, NaN where nothing was measured.
    intensity : (H, W) float32 in [0, 1].
    """
    f32 = np.float32
    h, w = camera.height, camera.width
    R = world_from_camera[:3, :3].astype(f32)
    origin = world_from_camera[:3, 3].astype(f32)
    view = dirs / _norm(dirs)[..., None]

    # the surface the sensor sees: a returning film patch, else the opaque hit
    use_film = surf.film_front & surf.film_return
    hit = surf.hit | use_film
    t = np.where(use_film, surf.film_t, surf.t)
    t = np.where(hit, t, f32(1.0)).astype(f32)
    normal = np.where(use_film[..., None], surf.film_normal, surf.normal)
    albedo = np.where(use_film, f32(0.55), surf.albedo)
    ret = np.where(use_film, f32(0.85), surf.return_prob)
    spec = np.where(use_film, f32(0.6), surf.specular)

    # projector light: shadows, incidence, fall-off
    proj = origin + R[:, 0] * f32(profile.baseline_m)
    L = origin - proj + dirs * t[..., None]
    dist_p = _norm(L)
    l_unit = L / np.maximum(dist_p, f32(1e-6))[..., None]
    idx = np.flatnonzero(hit)
    lit = np.zeros(h * w, dtype=bool)
    if idx.size:
        dp = dist_p.reshape(-1)[idx]
        seg = L.reshape(-1, 3)[idx] * ((dp - f32(0.004)) / dp)[:, None]
        lit[idx] = ~blocked(proj, seg)
    lit = lit.reshape(h, w)
    cos_p = np.abs(_dot(normal, l_unit))
    cos_c = np.abs(_dot(normal, view))
    ref = f32(np.median(t[hit])) if idx.size else f32(1.0)
    irr = cos_p * (ref / np.maximum(dist_p, f32(1e-3))) ** 2 * lit
    half = -(view + l_unit)
    half /= np.maximum(_norm(half), f32(1e-6))[..., None]
    spec_term = np.abs(_dot(normal, half)) ** 200

    # probability of a depth return
    ang_c = np.degrees(np.arccos(np.clip(cos_c, 0.0, 1.0)))
    ang_p = np.degrees(np.arccos(np.clip(cos_p, 0.0, 1.0)))
    p = ret * _ramp(ang_c, profile.grazing_limit_deg, profile.grazing_ramp_deg)
    p *= _ramp(ang_p, profile.grazing_limit_deg, profile.grazing_ramp_deg)
    p *= np.clip(albedo * irr / f32(profile.min_signal), 0.0, 1.0) ** 1.5
    p *= 1.0 - f32(profile.specular_dropout) * spec * spec_term
    p *= lit
    measured = hit & (rng.random((h, w), dtype=f32) < p) & (t <= profile.max_range_m)

    # depth noise along the ray
    sigma = f32(profile.noise_k_per_m) * t * t + f32(profile.noise_rel) * t
    sigma *= 1.0 + 0.5 * (1.0 / np.maximum(cos_c, f32(0.2)) - 1.0)
    sigma[use_film] *= 2.0
    s = profile.noise_corr_share
    noise = rng.standard_normal((h, w), dtype=f32) * f32(math.sqrt(1.0 - s))
    if s > 0:
        noise += gaussian_field(rng, (h, w), max(profile.noise_corr_px, 1.0)) * f32(math.sqrt(s))
    z = t + sigma * noise

    # depth edges: smoothing (consumer stereo), holes, mixed pixels
    edge, other = depth_edges(t, hit, profile.depth_edge_m)
    if profile.edge_smooth_px > 0:
        k = 2 * profile.edge_smooth_px + 1
        near = cv2.dilate(edge.astype(np.uint8), np.ones((k, k), np.uint8)).astype(bool) & hit
        smooth = masked_box_filter(z, hit, k)
        z = np.where(near & np.isfinite(smooth), smooth, z)
        holes = cv2.dilate(edge.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    else:
        holes = edge
    measured &= ~(holes & (rng.random((h, w), dtype=f32) < profile.edge_hole_prob))
    mix = edge & (rng.random((h, w), dtype=f32) < profile.mixed_pixel_prob)
    alpha = rng.uniform(0.1, 0.9, size=(h, w)).astype(f32)
    z = np.where(mix, alpha * z + (1.0 - alpha) * other, z)
    out = rng.random((h, w), dtype=f32) < profile.outlier_frac
    z = np.where(out, z + rng.uniform(-0.3, 0.3, size=(h, w)).astype(f32), z)
    measured &= z > 0.05

    u = ((np.arange(w) - camera.cx) / camera.fx).astype(f32)
    v = ((np.arange(h) - camera.cy) / camera.fy).astype(f32)
    zm = np.where(measured, z, f32(np.nan))
    points = np.empty((h, w, 3), dtype=f32)
    points[..., 0] = u[None, :] * zm
    points[..., 1] = v[:, None] * zm
    points[..., 2] = zm

    # intensity
    up = np.abs(normal[..., 2])
    if profile.projector_light:
        light = f32(profile.ambient) * (0.6 + 0.4 * up) + f32(1.0 - profile.ambient) * irr
    else:
        light = f32(profile.ambient) * (0.5 + 0.5 * up) + f32(1.0 - profile.ambient) * cos_p
    img = surf.albedo * np.where(surf.hit, light, f32(0.0))
    glint = f32(0.6) * surf.specular * spec_term * (lit if profile.projector_light else f32(1.0))
    img += np.where(use_film, f32(0.0), glint)
    ff = surf.film_front
    if ff.any():
        film_spec = np.abs(_dot(surf.film_normal[ff], half[ff])) ** 60
        img[ff] = 0.88 * img[ff] + 0.04 + 0.35 * film_spec
    off_axis = _dot(view, R[:, 2])
    level = float(np.median(light[surf.hit])) if surf.hit.any() else 1.0
    img *= f32(0.75 / max(level, 1e-3)) * off_axis**4
    shot = f32(0.02) * np.sqrt(np.clip(img, 0, None))
    img += rng.standard_normal((h, w), dtype=f32) * (f32(profile.intensity_noise) + shot)
    if profile.misregistration_px[1] > 0:
        mag = rng.uniform(*profile.misregistration_px)
        ang = rng.uniform(0.0, 2.0 * math.pi)
        shift = np.array([[1.0, 0.0, mag * math.cos(ang)], [0.0, 1.0, mag * math.sin(ang)]], dtype=np.float32)
        img = cv2.warpAffine(img.astype(f32), shift, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return points, np.clip(img, 0.0, 1.0).astype(f32)
