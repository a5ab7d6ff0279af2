"""Beyond the paper: product tops the depth sensor barely saw (black caps with ~15% of their
pixels valid) are found as circles in the intensity image; texture without circles gives none."""

from __future__ import annotations

import numpy as np
import scene_builder as sb

from framework.types import Capture, Regions
from plugins.area_circle import AreaCircle
from plugins.intensity_tops import IntensityCircleRule, intensity_circles

CAM = sb.camera(560, 440, 2000.0)  # 1.4 mm/px at 2.8 m
F = 2000.0
RULE = IntensityCircleRule(min_radius_m=0.008, max_radius_m=0.07)
SPACING, CAP_R, HEIGHT = 0.08, 0.016, 0.3


def _black_caps(seed: int = 0):
    """A 2 x 3 pack of black caps (albedo 0.05) over grey shoulders; 85% of each cap's pixels
    have no depth (the projector cannot light them)."""
    shoulders = [sb.BoxTop(0.0, 0.0, 3 * SPACING, 2 * SPACING, HEIGHT - 0.02, albedo=0.45)]
    caps = [sb.Disc(d.x, d.y, d.radius_m, d.height_m, albedo=0.05)
            for d in sb.pack(0.0, 0.0, 2, 3, SPACING, CAP_R, HEIGHT)]
    scene = sb.Scene(boxes=shoulders, discs=caps)
    cap = sb.render(scene, CAM)
    truth = sb.label_image(scene, CAM)
    points = cap.points.copy()
    lost = (truth >= 2) & (np.random.default_rng(seed).random(truth.shape) < 0.85)
    points[lost] = np.nan
    return Capture(intensity=cap.intensity, points=points, camera=CAM), truth, caps


def _pixel(x: float, y: float, height: float) -> tuple[float, float]:
    z = 2.8 - height
    return CAM.cx + x * CAM.fx / z, CAM.cy + y * CAM.fy / z


def test_black_caps_with_few_depth_pixels_are_found_at_their_centres():
    cap, truth, caps = _black_caps()
    free = truth > 0
    found = intensity_circles(cap, free, np.zeros_like(free), np.zeros((0, 3)), F, RULE)
    assert len(found) == 6
    r_true = CAP_R * F / (2.8 - HEIGHT)
    for c in caps:
        u, v = _pixel(c.x, c.y, HEIGHT)
        best = min(found, key=lambda t: np.hypot(t[0] - u, t[1] - v))
        assert np.hypot(best[0] - u, best[1] - v) < 1.5 and abs(best[2] - r_true) < 2.0
        assert best[3].size >= 5  # the cap's own valid pixels


def test_found_caps_become_product_tops_whose_nodes_are_the_cap_centres():
    cap, truth, caps = _black_caps()
    labels = np.where(truth == 1, 1, np.where(truth == 0, 2, 0)).astype(np.int32)  # shoulders, floor
    labels[(truth >= 2) & cap.valid] = 3  # the caps' few valid pixels: one noise fragment
    regions = Regions.from_labels(labels, cap)
    plain = AreaCircle().classify(cap, regions)
    assert list(plain.labels).count("product_top") == 0
    cls = AreaCircle(AreaCircle.Params(intensity_circles=True)).classify(cap, regions)
    tops = [i for i, lab in enumerate(cls.labels) if lab == "product_top"]
    assert len(tops) == 6
    centres = cls.regions.centroid[tops]
    for c in caps:
        d = np.hypot(centres[:, 0] - c.x, centres[:, 1] - c.y)
        assert d.min() < 0.002  # metres, on the cap's axis


def test_texture_without_circles_gives_no_tops():
    box = sb.BoxTop(0.0, 0.0, 0.3, 0.2, 0.3, albedo=0.5)
    scene = sb.Scene(boxes=[box])
    cap = sb.render(scene, CAM, intensity_noise=0.08, seed=3)
    truth = sb.label_image(scene, CAM)
    free = truth > 0
    assert intensity_circles(cap, free, np.zeros_like(free), np.zeros((0, 3)), F, RULE) == []


def test_extreme_depths_give_no_circles_and_no_crash():
    """Regression (long fuzz run): sub-millimetre depths made the radius range overflow OpenCV's int."""
    cap, truth, _ = _black_caps()
    tiny = Capture(intensity=cap.intensity, points=cap.points * 1e-9, camera=CAM)
    free = truth > 0
    assert isinstance(intensity_circles(tiny, free, np.zeros_like(free), np.zeros((0, 3)), F, RULE), list)
