"""Classifier ``area_circle``: box top, product top, noise or support, by metric area, circle
evidence and height above the surroundings (seed paper, section 3.2.2).

Units and frames: metres in the camera frame (x right, y down, z forward); areas are the
regions' metric areas (``Regions.area_m2``, from the 3D points, not pixel counts); circle radii
are metric and converted to pixels at each region's depth (``r_px = r_m * f / z``). Circles in
``details["circle"]`` are (u, v, r_px) in the capture's pixels (not a region crop's; when the
engine runs on its work area, the work area's: the recorder places them in the view).

Rules, in order:

1. ``support`` (never offered to the robot): things items stand on. A region is support when
   (a) along its outer border (a metric ring just outside it, valid pixels only) more than
   ``support_higher_frac`` of the ring is higher than the region's plane by ``support_step_m``:
   an item top steps down to lower surfaces or meets coplanar neighbours on most of its border,
   while the floor and deck boards are overlooked by the items standing on them; or (b) it is
   roughly horizontal and within ``support_level_tol_m`` of a support level. Support levels are
   the planes of the horizontal regions found by (a) in the lowest ``support_level_span_m`` of
   the scene (floor and pallet deck), so a deck-board end sticking out from under a box, whose
   own border is mostly floor, is caught by the level of the other boards, while a box top in a
   well between taller boxes higher up never defines a level for its whole layer.
2. ``box``: area at least ``box_min_area_m2``. Beyond the paper, with ``touching_discs``, a box
   region that fills little of its minimum-area rectangle and is two or more equal touching
   circles of product-top radius (:mod:`plugins.touching_discs`) becomes that many product tops;
   box regions are split at seams into identical cartons (:mod:`plugins.carton_seams`).
3. ``product_top`` / ``noise``: smaller regions are searched for a circle. Region holes are
   filled first (a paper-roll top is a ring, a can lid may be split into rim and panel), so the
   outline is the outer circle; ``cv2.HoughCircles`` runs on the filled mask of the region's crop
   with the metric radius range, and a least-squares (Kasa) fit of the outer contour is the
   fallback. A circle is accepted only when the outline follows it (``circle_min_edge_support``
   of its circumference within ``circle_edge_tol_m`` of the outline, never less than one pixel)
   and the region fills it
   (``circle_min_coverage``), so an inscribed circle of an irregular film blob is rejected. The
   product top keeps only its pixels inside the circle. Product tops with concentric circles
   (a lid's rim and its recessed panel) are merged into the outer one.

Option ``curved_min_deg`` (off by default): a box-sized region whose surface normals turn by
more than this angle further across it than along it (:func:`normal_spreads_deg`; a cylinder
turns one way only, a domed sack both ways, sensor noise on a flat top cancels) is ``curved``
instead of ``box``: the mantle of a keg, drum or big roll lying on its side, for a cylinder fitter.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from concurrent.futures import Future
from typing import NamedTuple

import cv2
import numpy as np
from pydantic import Field, model_validator

from framework.geometry import masked_box_filter, scene_up
from framework.hookspecs import hookimpl
from framework.parallel import background, shared_map
from framework.region_planes import height_spreads, plane_scatters
from framework.robust import MAD_TO_SIGMA, segment_medians
from framework.stages import CLASSIFIER, Stage, StageParams
from framework.types import Camera, Capture, Classification, Regions
from plugins.carton_seams import SeamRule, split_at_seams, split_pixels
from plugins.circle_evidence import circle_evidence, hole_filled, outline_distance
from plugins.intensity_tops import CircleSearch, IntensityCircleRule, accept_circles, circle_search
from plugins.touching_discs import DiscRule, disc_parts, touching_discs

BOX, PRODUCT_TOP, NOISE, SUPPORT = "box", "product_top", "noise", "support"
CURVED = "curved"
SPREAD_PERCENTILES = (10.0, 90.0)
"""Percentiles of the normals' angles whose difference is a region's normal spread."""
NORMAL_REACH_PX = 3
"""A capture normal mixes in points this many pixels away (5x5 smoothing, then 3x3 Sobel): the
normal spread uses only region pixels at least this far inside the region's border."""


_MIN_EDGE_TOL_PX = 1.0
"""The circle outline tolerance is never below one pixel: outline pixel centres lie up to ~0.7 px
from the true rim, so a metric tolerance finer than the pixel footprint rejects every circle."""


class AreaCircle(Stage):
    """Metric area split into box tops and product-top candidates; circles confirm products;
    a border-height rule and support levels reject the floor and pallet deck."""

    kind = CLASSIFIER
    name = "area_circle"

    class Params(StageParams):
        box_min_area_m2: float = Field(default=0.016, gt=0.0, le=10.0)
        """Regions at least this large (metric area) are box tops; smaller ones product tops or noise."""
        circle_min_radius_m: float = Field(default=0.008, gt=0.0, le=0.5)
        """Smallest product-top radius searched (caps are ~14 mm)."""
        circle_max_radius_m: float = Field(default=0.07, gt=0.0, le=0.5)
        """Largest product-top radius searched (paper rolls ~55-65 mm)."""
        circle_edge_tol_m: float = Field(default=0.003, gt=0.0, le=0.05)
        """A circle point supports the circle when the region outline is this close."""
        circle_min_edge_support: float = Field(default=0.6, gt=0.0, le=1.0)
        """Fraction of the circumference that the region outline must follow."""
        circle_min_coverage: float = Field(default=0.75, gt=0.0, le=1.0)
        """Fraction of the circle's disc the (hole-filled) region must cover."""
        intensity_circles: bool = False
        """Beyond the paper: product tops the depth sensor barely saw (black caps, dark film) are
        found as circles in the intensity image over noise and unassigned pixels
        (:mod:`plugins.intensity_tops`); their node is the circle's centre."""
        intensity_max_radius_m: float = Field(default=0.04, gt=0.0, le=0.5)
        """Largest radius searched in the intensity image (black caps ~15 mm, can lids ~33 mm;
        the search costs time in proportion to the radius range)."""
        intensity_edge_band: bool = False
        """Beyond the paper: ``intensity_circles`` also takes a circle whose inner disc is
        ``intensity_min_contrast`` brighter than the thin band just outside it (a can lid inside
        its darker rim recess, packed among lids as bright as itself), not only one whose disc
        differs from the wider ring around it."""
        intensity_absorb_fragments: bool = False
        """Beyond the paper: ``intensity_circles`` also searches over product tops found in depth,
        and a circle takes in the product-top regions lying mostly inside it whose own circle is
        not concentric with it: pieces of one lid or cap that the depth noise broke up (RGB-D
        cameras at 1-2 m) become one top centred on the circle."""
        intensity_refine_centres: bool = False
        """Beyond the paper: each ``intensity_circles`` top is centred on its rim's centre refined in
        the image (:func:`plugins.intensity_tops.refined_centre`) rather than on the Hough centre,
        which moves by up to a pixel with the search window (the accumulator's grid); the pack
        cuts read millimetre gaps from these centres."""
        intensity_min_contrast: float = Field(default=0.05, ge=0.0, le=1.0)
        """``intensity_circles``: mean intensity step between a circle's disc and the ring around it
        (intensity in [0, 1]) that makes it a rim rather than texture."""
        intensity_small_min_agreement: float = Field(default=0.95, ge=0.0, le=2.0)
        """``intensity_circles``: how radially and one-way the intensity gradient must cross a circle
        under 7 px radius, which OpenCV's ``HOUGH_GRADIENT_ALT`` cannot find and classic Hough
        proposes (:func:`plugins.intensity_tops.rim_agreement`: a cap's rim 0.98-1.0, texture up to
        0.97); above 1 no such circle is searched."""
        circle_dropouts: bool = False
        """Beyond the paper: a region without a circle that borders pixels without depth (a
        specular can lid, a dark cap) is searched again with those pixels as unknown, not as
        outside the product (:func:`find_circle_with_dropouts`); such a top's centroid (its
        surface-graph node) is then its circle's centre on its plane, since the mean of the
        pixels the sensor saw lies off the product's axis."""
        circle_min_region_share: float = Field(default=0.0, ge=0.0, le=1.0)
        """Beyond the paper, 0 = off: a region whose circle holds less than this share of its pixels
        and that is a filled rectangle (``rect_*``) is a carton product's oblong top, not a round
        top with noise around it: it is not cut down to the circle (which would shift its centre)."""
        product_max_tilt_deg: float = Field(default=20.0, ge=0.0, le=90.0)
        """A product top (cap, lid, roll end) is flat and level: its normal lies within this angle
        of "up"; sloped fragments (bottle shoulders, film folds) are noise."""
        product_slope_noise_k: float = Field(default=0.0, ge=0.0, le=100.0)
        """Beyond the paper, 0 = off: a small region tilted beyond ``product_max_tilt_deg`` still
        counts as level when its heights along "up" spread less than this many times the sensor's
        noise, measured as the median scatter of the capture's box-sized faces about their own
        planes (:func:`noise_level`): its tilt is the noise, not a slope (a lid under 1-2 cm of
        consumer-stereo noise)."""
        drop_tops_below_tops: bool = False
        """Beyond the paper: a product top's circle that encloses the circle of a product top at
        least ``support_step_m`` higher is a lower part of that product (a bottle's shoulder
        ring around its cap, seen by a precise sensor), not a top: it becomes noise."""
        product_min_lower_frac: float = Field(default=0.1, ge=0.0, le=1.0)
        """A product top stands out: at least this fraction of its border ring drops below it
        (shoulders, gaps between products); fragments lying among higher tops do not."""
        seam_min_span: float = Field(default=0.0, ge=0.0, le=1.0)
        """Beyond the paper: a box region is split where seam lines (a luminance step or depth
        dropouts) cross it from side to side over at least this fraction of its width, at equal
        fractions of its length: identical cartons pressed together with no depth seam. 0
        disables it."""
        seam_contrast: float = Field(default=0.1, gt=0.0, le=1.0)
        """Intensity step (intensity in [0, 1]) that makes a seam pixel."""
        seam_min_side_m: float = Field(default=0.1, gt=0.0, le=2.0)
        """Each part of a split is at least this long."""
        seam_max_parts: int = Field(default=6, ge=2, le=20)
        """Most equal parts one box region may be split into at seams."""
        seam_max_turn_deg: float = Field(default=1.5, ge=0.0, le=10.0)
        """Seams are searched turned by up to this angle from the region's rectangle axes."""
        seam_max_part_difference: float = Field(default=1.0, gt=0.0, le=1.0)
        """Beyond the paper: a seam split is kept only when its parts' mean intensities differ by
        at most this fraction of the brightest part's (identical cartons look alike; a carton whose
        print changes at its middle is one carton); 1 disables the check."""
        seam_repeat_min_ncc: float = Field(default=0.0, ge=0.0, le=1.0)
        """Beyond the paper, 0 = off: a box region with no seam is still split into ``k`` equal
        parts when its print repeats with that period (identical cartons pressed together with no
        visible gap): every part must match the first with at least this normalised
        cross-correlation of the high-passed intensity."""
        seam_flap_check: bool = False
        """Beyond the paper: a box region is not split in two along the middle of its longer side
        (where a regular slotted carton's flaps meet, often taped) unless each half shows its own
        flap seam there too (two cartons side by side); product tops are not checked."""
        product_seam_split: bool = False
        """Beyond the paper: a level region without a circle that is too large for one product top
        is split at seams (the rule of ``seam_min_span``, parts at least ``rect_min_side_m``) when
        every part is then a rectangular product top (carton products pressed together in a pack)."""
        product_seam_split_rect: bool = False
        """Beyond the paper: ``product_seam_split`` is also tried on regions that already pass as one
        rectangular product top (two or four carton products merged across a seam look like one
        larger carton)."""
        box_product_split: bool = False
        """Beyond the paper: a box-sized region that no carton seam splits is split at seams into
        product tops (the rule of ``product_seam_split``) when every part is a rectangular product
        top and a product top of the parts' size lies beside it at its level, one part spacing from
        a part (within the surface graph's 4 mm / 5%): carton products of a pack segmented
        together, next to the same pack's products found one by one (:func:`products_beside`).
        Tried after the other splits, so the tops they made count as neighbours too."""
        box_product_lattice: bool = False
        """Beyond the paper: a box region that carton seams split into cartons is instead split into
        product tops when its seams continue at product scale: the product-top split of the whole
        region (the rule of ``product_seam_split``) gives at least three parts per carton part, each a
        rectangular product top below ``box_min_area_m2`` (a layer of carton products pressed
        together, whose seams the carton rule can only take a few at a time)."""
        rect_min_side_m: float = Field(default=0.025, gt=0.0, le=0.5)
        """Beyond the paper: a small region without a circle is still a product top when it is a
        filled rectangle (a carton's top in a shrink-wrapped pack) with sides of at least this..."""
        rect_max_side_m: float = Field(default=0.15, gt=0.0, le=0.5)
        """... and at most this ..."""
        rect_max_aspect: float = Field(default=2.5, ge=1.0, le=20.0)
        """... no longer than this times its width ..."""
        rect_min_fill: float = Field(default=0.7, gt=0.0, le=1.0)
        """... filling at least this fraction of its minimum-area rectangle (1 disables it)."""
        concentric_tol_m: float = Field(default=0.006, ge=0.0, le=0.1)
        """Product tops whose circle centres are closer than this, one inside the other, merge."""
        support_ring_m: float = Field(default=0.015, gt=0.0, le=0.5)
        """Width of the ring just outside a region that is compared with the region's plane."""
        support_step_m: float = Field(default=0.02, gt=0.0, le=1.0)
        """A ring pixel is higher than the region when this far above its plane (along its normal)."""
        support_noise_k: float = Field(default=3.0, ge=0.0, le=100.0)
        """Border heights count only beyond this many robust standard deviations of the region's
        own points about its plane (when more than ``support_step_m``): noise-proof on RGB-D."""
        support_higher_frac: float = Field(default=0.6, gt=0.0, le=1.0)
        """A region whose ring is higher than it on more than this fraction is support."""
        support_min_ring_px: int = Field(default=12, ge=1, le=100000)
        """Fewest valid ring pixels for the border rule to decide (else it abstains)."""
        support_level_tol_m: float = Field(default=0.03, gt=0.0, le=1.0)
        """Height tolerance when comparing the ground with other large horizontal surfaces."""
        support_level_span_m: float = Field(default=0.2, ge=0.0, le=5.0)
        """Everything up to this height above the ground is support: pallets are 0.1-0.17 m
        high (EUR 0.144 m) and no item top lies within a few centimetres of the deck."""
        support_span_spares_tops: bool = True
        """... except product-top-sized regions outlined by a circle whose border drops below them
        (:func:`tops_in_span`): can lids on a deck seen without the floor (a close view)."""
        span_top_max_higher_frac: float = Field(default=0.1, ge=0.0, le=1.0)
        """... and whose border ring is higher on at most this fraction (lids in a close view: at
        most 2%; the deck seen between cans on it: 15-46%, on 640x512 at 2.8 m)."""
        span_top_min_circle_share: float = Field(default=0.7, ge=0.0, le=1.0)
        """... and whose circle holds at least this share of its pixels (a disc: all; a square: 79%;
        a piece of a deck board 35 x 22 mm: 49%)."""
        ground_min_area_m2: float = Field(default=0.05, gt=0.0, le=100.0)
        """Smallest horizontal region that can be the ground (floor) the pallet stands on."""
        ground_max_lower_frac: float = Field(default=0.05, ge=0.0, le=1.0)
        """The ground has (almost) nothing lower around it: at most this fraction of its ring."""
        ground_max_below_frac: float = Field(default=0.05, ge=0.0, le=1.0)
        """... nor below it anywhere: at most this fraction of all measured points (stray returns)."""
        ground_min_points_frac: float = Field(default=0.05, gt=0.0, le=1.0)
        """A floor seen only in pieces (no region large enough): the lowest level holding this
        fraction of the measured points is the ground, when a large horizontal region has more
        than ``ground_max_below_frac`` of the points below it."""
        support_max_tilt_deg: float = Field(default=15.0, ge=0.0, le=90.0)
        """Roughly horizontal: normal within this angle of the camera's viewing axis."""
        touching_discs: bool = False
        """Beyond the paper: a box-sized region filling little of its minimum-area rectangle that
        is two or more equal touching circles of product-top radius (roll or can tops joined where
        they touch) is split into those product tops (``plugins/touching_discs.py``)."""
        curved_min_deg: float = Field(default=0.0, ge=0.0, le=180.0)
        """Beyond the paper, 0 = off: a box-sized region whose normals spread further across than
        along the direction they turn in by more than this angle (10th to 90th percentile; a lying
        cylinder seen from above 40-90 deg, a domed sack 5-25, a flat top ~0) is ``curved``."""
        curved_smooth_m: float = Field(default=0.02, gt=0.0, le=0.2)
        """Before their spread is measured, normals are averaged over a window this wide (within the
        region): per-pixel normals of a flat top scatter by ~15 deg at 1.4 mm pixels."""

        @model_validator(mode="after")
        def _radius_order(self) -> AreaCircle.Params:
            if self.circle_min_radius_m >= self.circle_max_radius_m:
                raise ValueError(f"circle_min_radius_m ({self.circle_min_radius_m}) must be smaller than "
                                 f"circle_max_radius_m ({self.circle_max_radius_m})")
            return self

    def _edge_tol_px(self, regions: Regions, i: int, f: float) -> float:
        """The circle outline tolerance of region ``i`` in pixels (never below one pixel)."""
        return max(self.params.circle_edge_tol_m * f / float(regions.centroid[i, 2]), _MIN_EDGE_TOL_PX)

    def _touching_discs(self, regions: Regions, i: int, f: float) -> np.ndarray | None:
        """(K, 3) u, v, r_px (image) of the equal touching product tops region ``i`` is made of, or None."""
        z = float(regions.centroid[i, 2])
        if not np.isfinite(z) or z <= 0:
            return None
        tol = self._edge_tol_px(regions, i, f)
        mask, filled, a0, b0 = _filled_crop(regions, int(regions.ids[i]), max(3, int(np.ceil(tol)) + 2))
        discs = touching_discs(mask, filled, self._radius_px(z, f), tol, DiscRule())
        return None if discs is None else discs + np.array([a0, b0, 0.0])

    def _top_circle(self, capture: Capture, regions: Regions, f: float, cache: dict[int, _TopCircle],
                    i: int) -> _TopCircle:
        """The circle outlining region ``i`` (a position) at product-top radius for its depth
        (:func:`find_circle`, then across dropouts with ``circle_dropouts``; ``in_part`` when only
        that found it), or none; kept in ``cache`` (one per capture: the support rule and the
        classification ask for the same regions)."""
        hit = cache.get(i)
        if hit is not None:
            return hit
        p = self.params
        z = float(regions.centroid[i, 2])
        out = _TopCircle(None, False)
        if np.isfinite(z) and z > 0:
            rid, rng, tol_px = int(regions.ids[i]), self._radius_px(z, f), self._edge_tol_px(regions, i, f)
            circ = find_circle(regions, rid, rng, tol_px, p.circle_min_edge_support, p.circle_min_coverage)
            if circ is not None:
                out = _TopCircle(circ, False)
            elif p.circle_dropouts:
                circ = find_circle_with_dropouts(regions, rid, capture.valid, rng, tol_px, p.circle_min_edge_support,
                                                 p.circle_min_coverage)
                out = _TopCircle(circ, circ is not None)
        cache[i] = out
        return out

    def _is_product_circle(self, capture: Capture, regions: Regions, f: float, cache: dict[int, _TopCircle],
                           i: int) -> bool:
        """Whether region ``i`` (a position) is outlined by a product-top circle (:meth:`_top_circle`)
        that holds at least ``span_top_min_circle_share`` of its pixels (not the end of a strip)."""
        circ = self._top_circle(capture, regions, f, cache, i).circle
        return circ is not None and circle_share(regions, int(regions.ids[i]), circ, self._edge_tol_px(
            regions, i, f)) >= self.params.span_top_min_circle_share

    def _radius_px(self, z: float, f: float) -> tuple[float, float]:
        """The product-top radius range in pixels at depth ``z`` (focal length ``f`` pixels)."""
        return self.params.circle_min_radius_m * f / z, self.params.circle_max_radius_m * f / z

    def _intensity_rule(self) -> IntensityCircleRule:
        p = self.params
        return IntensityCircleRule(min_radius_m=p.circle_min_radius_m,
                                   max_radius_m=min(p.circle_max_radius_m, p.intensity_max_radius_m),
                                   min_contrast=p.intensity_min_contrast, edge_band=p.intensity_edge_band,
                                   refine_centres=p.intensity_refine_centres,
                                   small_min_agreement=p.intensity_small_min_agreement)

    def _start_intensity_search(self, capture: Capture, regions: Regions, support: np.ndarray,
                                f: float, roi: tuple[int, int, int, int] | None) -> Future[_EarlySearch] | None:
        """The intensity-circle search (:func:`plugins.intensity_tops.circle_search`) started on
        the helper thread as soon as support and box-sized regions are known, so that it runs
        while the product tops and the seams are found; None when there is no load to search.

        It covers every pixel of no region or of a region that is neither support nor box-sized,
        within ``roi``, the bounding box of the regions that are not support (the load as
        segmented, :func:`load_window`).
        With fragments absorbed (``intensity_absorb_fragments``) that is what the search covers
        in the end (the noise, the unassigned pixels and the product tops) unless a region was
        split or a product top cut to its circle at the load's edge; :meth:`_add_intensity_tops`
        reuses its circles only when its input is the same."""
        if roi is None:
            return None
        searched = np.ones(int(regions.ids.max(initial=0)) + 1, bool)  # (label 0, no region: searched)
        searched[regions.ids[support | (regions.area_m2 >= self.params.box_min_area_m2)]] = False
        searched = np.take(searched, regions.labels)
        rule = self._intensity_rule()

        def search() -> _EarlySearch:
            early = circle_search(capture, searched, f, rule, roi)
            return _EarlySearch(searched, roi, early, np.zeros((0, 3)) if early is None else early.run())

        return background(search)

    def _add_intensity_tops(self, capture: Capture, regions: Regions, new_labels: np.ndarray, labels: list[str],
                            circles: np.ndarray, split_ids: list[int], next_id: int, f: float,
                            seen_extra: list[tuple[int, tuple[float, float, float]]],
                            seams: np.ndarray | None = None,
                            early: _EarlySearch | None = None,
                            window: tuple[int, int, int, int] | None = None) -> tuple[list[int], int]:
        """Product tops found as circles in the intensity image over noise and unassigned pixels
        (:func:`plugins.intensity_tops.intensity_circles`): each becomes a new region in
        ``new_labels`` (in place) with label ``product_top``; returns the updated changed-ids
        list and next free id, and appends ``(label position, circle)`` to ``seen_extra``.

        ``seams`` (flat pixel indices) are the seams of split regions: no top fits in one, so the
        search skips them. ``early`` is the search :meth:`_start_intensity_search` ran and its
        circles, reused when its input equals this search's. ``window`` is the image window
        searched (:func:`load_window` of the regions before refinement); without it, the bounding
        box of the regions that are not support now."""
        p = self.params
        # 1 unassigned, 2 support, 3 box or other surface, 4 product top, 5 noise
        ids = list(regions.ids) + [r for r in split_ids if r >= int(regions.ids.max()) + 1]
        # sized for every id: a region may have lost all its pixels to refinement or a split
        code = np.full(max(int(new_labels.max()), int(max(ids))) + 1, 1, np.int8)
        for rid, lab in zip(ids, labels, strict=False):
            code[int(rid)] = {NOISE: 5, SUPPORT: 2, PRODUCT_TOP: 4}.get(lab, 3)
        code[0] = 1
        cls_img = np.take(code, new_labels)  # (a gather: 1.7x faster than code[new_labels])
        # the pallet's load: where new tops can be (not the floor's dropouts). The window stays the
        # one of the load as segmented: refining a top at the load's edge (a pixel or two) would
        # otherwise move the Hough accumulator's grid and change circles far from it
        load = cls_img >= 3
        roi = _bounding_window(load) if window is None else (window if load.any() else None)
        if roi is None:
            return split_ids, next_id
        rule = self._intensity_rule()
        flat = new_labels.reshape(-1)
        known = circles[np.isfinite(circles[:, 2])]
        free = (cls_img == 1) | (cls_img == 5)
        fragments = np.where(cls_img == 4, new_labels, 0) if p.intensity_absorb_fragments else None
        searched = free if fragments is None else free | (fragments > 0)
        if seams is not None and seams.size:
            searched.reshape(-1)[seams] = False
        if early is not None and early.roi == roi and np.array_equal(early.searched, searched):
            found = early.found  # the same pixels searched in the same window: the same circles
        else:
            search = circle_search(capture, searched, f, rule, roi)
            if search is None:
                found = np.zeros((0, 3))
            elif early is not None and search.same_input(early.search):
                found = early.found  # (the same input: the same circles)
            else:
                found = search.run()
        position = {int(rid): k for k, rid in enumerate(ids)}
        for u, v, r, pix in accept_circles(capture, found, free, (cls_img == 2) | (cls_img == 4), known, f, rule,
                                           fragments):
            pix = pix[flat[pix] >= 0]
            if pix.size == 0:
                continue
            lost = [int(x) for x in np.unique(flat[pix]) if x > 0]
            split_ids.extend(lost)  # noise regions (and absorbed fragments) lose pixels
            for rid in lost:
                k = position.get(rid)
                if k is not None and labels[k] == PRODUCT_TOP:
                    labels[k] = NOISE  # a fragment's leftover pixels, if any, are noise
                    circles[k] = np.nan
            flat[pix] = next_id
            labels.append(PRODUCT_TOP)
            seen_extra.append((len(labels) - 1, (u, v, r)))
            split_ids.append(next_id)
            next_id += 1
        return split_ids, next_id

    def emitted_labels(self) -> frozenset[str]:
        base = frozenset({BOX, PRODUCT_TOP, NOISE, SUPPORT})
        return base | {CURVED} if self.params.curved_min_deg > 0 else base

    def classify(self, capture: Capture, regions: Regions) -> Classification:
        p = self.params
        n = len(regions)
        cam = capture.camera
        f = float(np.sqrt(cam.fx * cam.fy))
        labels = [NOISE] * n
        circles = np.full((n, 3), np.nan)
        higher, lower = border_height_fractions(capture, regions, p.support_ring_m, p.support_step_m,
                                                p.support_min_ring_px, p.support_noise_k)
        circle_cache: dict[int, _TopCircle] = {}
        support = support_mask(regions, higher, lower, p, capture.points, capture.outside_ground,
                               functools.partial(self._is_product_circle, capture, regions, f, circle_cache))
        # the intensity search needs only the support: it starts before anything else is decided
        window = load_window(regions, support) if p.intensity_circles and n else None
        search = self._start_intensity_search(capture, regions, support, f, window) \
            if p.intensity_circles and p.intensity_absorb_fragments and n else None
        up = up_direction(regions, p.support_max_tilt_deg, capture.outside_ground)
        cos_up = np.nan_to_num(regions.normal @ up) if n else np.zeros(0)
        level = cos_up >= np.cos(np.radians(p.product_max_tilt_deg))
        if p.product_slope_noise_k > 0 and n:
            small = regions.area_m2 < p.box_min_area_m2
            level |= noise_level(capture, regions, ~level & small, ~small, up, p.product_slope_noise_k)
        stands_out = np.nan_to_num(lower, nan=1.0) >= p.product_min_lower_frac
        seam_parts: list[int] = []
        product_parts: list[int] = []
        seen_in_part = np.zeros(n, dtype=bool)  # product tops whose circle was found across dropouts
        seam_rule = SeamRule(min_span=p.seam_min_span, contrast=p.seam_contrast, min_side_m=p.seam_min_side_m,
                             max_parts=p.seam_max_parts, max_turn_deg=p.seam_max_turn_deg,
                             repeat_min_ncc=p.seam_repeat_min_ncc, max_part_difference=p.seam_max_part_difference,
                             flap_seams=p.seam_flap_check)
        # a pack's carton products: no flap seams
        product_rule = dataclasses.replace(seam_rule, min_side_m=p.rect_min_side_m, flap_seams=False)
        lattice_rule = dataclasses.replace(product_rule, max_parts=max(product_rule.max_parts, 12))
        two_products = (regions.area_m2 >= 2 * p.rect_min_side_m ** 2) & (p.seam_min_span > 0)  # room to split
        disc_regions: list[tuple[int, np.ndarray]] = []  # box regions made of touching discs
        for i in range(n):
            if support[i]:
                labels[i] = SUPPORT
            elif regions.area_m2[i] >= p.box_min_area_m2:
                labels[i] = BOX
                discs = self._touching_discs(regions, i, f) if p.touching_discs and level[i] else None
                if discs is not None:
                    disc_regions.append((i, discs))
                    continue
                if p.seam_min_span > 0:
                    seam_parts.append(i)
                if p.curved_min_deg > 0 and is_curved(capture, regions, int(regions.ids[i]), p):
                    labels[i] = CURVED
            elif not level[i]:
                continue  # a sloped fragment (bottle shoulder, film fold): noise
            else:
                z = float(regions.centroid[i, 2])
                if not np.isfinite(z) or z <= 0:
                    continue
                tol_px = self._edge_tol_px(regions, i, f)
                circ = None
                if stands_out[i]:
                    circ, seen_in_part[i] = self._top_circle(capture, regions, f, circle_cache, i)
                side_px = (p.rect_min_side_m * f / z, p.rect_max_side_m * f / z)
                oblong = (circ is not None and p.circle_min_region_share > 0 and p.rect_min_fill < 1.0
                          and circle_share(regions, int(regions.ids[i]), circ, tol_px) < p.circle_min_region_share
                          and is_rectangular(regions, int(regions.ids[i]), side_px, p.rect_max_aspect,
                                             p.rect_min_fill))
                if oblong:
                    circ = None  # a carton product's oblong top: its inscribed circle is no product top
                    seen_in_part[i] = False
                if circ is not None:
                    labels[i] = PRODUCT_TOP
                    circles[i] = circ
                elif p.rect_min_fill < 1.0 and (oblong or is_rectangular(
                        regions, int(regions.ids[i]), side_px, p.rect_max_aspect, p.rect_min_fill)):
                    labels[i] = PRODUCT_TOP  # a carton product's square top (shrink-wrapped packs)
                    if p.product_seam_split_rect and two_products[i]:
                        product_parts.append(i)  # ... or several pressed together, split where seams show
                elif p.product_seam_split and two_products[i]:
                    product_parts.append(i)
        if p.drop_tops_below_tops:
            for i in np.flatnonzero(tops_below_tops(circles, regions.centroid @ up, labels, p.support_step_m)):
                labels[i] = NOISE
                circles[i] = np.nan
        new_labels = refine_product_tops(regions, labels, circles, p.concentric_tol_m * f
                                               / np.maximum(regions.centroid[:, 2], 1e-6))
        split_ids: list[int] = []
        next_id = int(new_labels.max()) + 1
        splits = [(i, seam_rule, BOX) for i in seam_parts] + [(i, product_rule, PRODUCT_TOP) for i in product_parts]
        known = KnownTops.of(regions, np.array([lab == PRODUCT_TOP for lab in labels[:n]], dtype=bool))
        beside_later: list[int] = []  # boxes no seam split: carton products beside tops? (after the splits)
        seams: list[np.ndarray] = [np.zeros(0, np.int64)]  # pixels of the seams split regions were cut along

        def write(i: int, pix: np.ndarray, part: np.ndarray, part_labels: list[str]) -> None:
            nonlocal next_id, circles, higher
            k_parts = int(part.max())
            next_id = _write_parts(new_labels, pix, part, k_parts, next_id, split_ids, int(regions.ids[i]))
            seams.append(pix[part == 0])
            labels.extend(part_labels)
            circles = np.vstack([circles, np.full((k_parts, 3), np.nan)])
            higher = np.append(higher, np.full(k_parts, higher[i]))
            known.add(capture, regions.labels.shape[1], pix, part, [lab == PRODUCT_TOP for lab in part_labels])

        def seam_split(task: tuple[int, SeamRule, str]
                       ) -> tuple[tuple[np.ndarray, np.ndarray] | None, list[str] | None]:
            i, rule, part_label = task
            parts = split_at_seams(capture, regions, int(regions.ids[i]), rule, f)
            if parts is not None and part_label == BOX and p.box_product_lattice:
                fine = product_lattice(capture, regions, i, parts, lattice_rule, f, p)
                if fine is not None:  # the "cartons" are blocks of a lattice of carton products
                    return fine[:2], fine[2]
            return parts, None  # (part labels per part only when the parts differ)

        # the splits are searched on both threads (pure), then written in order
        for (i, _, part_label), (parts, part_labels) in zip(splits, shared_map(seam_split, splits), strict=True):
            if parts is None:
                if part_label == BOX and p.box_product_split:
                    beside_later.append(i)
                continue
            if part_label == PRODUCT_TOP and not all(part_rectangles(regions, i, *parts, f, p)):
                continue
            write(i, *parts, part_labels if part_labels is not None else [part_label] * int(parts[1].max()))
        for i in beside_later:  # a pack's carton products segmented as one box, its mates found beside it?
            beside = tops_beside(known, regions, i, up, p.support_step_m)
            if not beside.any():
                continue
            parts = split_at_seams(capture, regions, int(regions.ids[i]), product_rule, f)
            if parts is not None and products_beside(capture, regions, i, *parts, known, beside) and \
                    all(part_rectangles(regions, i, *parts, f, p)):  # (no rectangles: it stays a box)
                write(i, *parts, [PRODUCT_TOP] * int(parts[1].max()))
        for i, discs in disc_regions:
            pix = regions.pixels(int(regions.ids[i]))
            part = disc_parts(pix, regions.labels.shape[1], discs, self._edge_tol_px(regions, i, f))
            next_id = _write_parts(new_labels, pix, part, len(discs), next_id, split_ids, int(regions.ids[i]))
            seams.append(pix[part == 0])
            labels.extend([PRODUCT_TOP] * len(discs))
            circles = np.vstack([circles, discs])
            higher = np.append(higher, np.full(len(discs), higher[i]))
        seen_extra: list[int] = []  # positions (in labels) of tops found in the intensity image
        if p.intensity_circles and n:
            split_ids, next_id = self._add_intensity_tops(capture, regions, new_labels, labels, circles, split_ids,
                                                          next_id, f, seen_extra, np.concatenate(seams),
                                                          search.result() if search is not None else None,
                                                          window)
            circles = np.vstack([circles, np.full((len(labels) - len(circles), 3), np.nan)])
            higher = np.append(higher, np.full(len(labels) - len(higher), np.nan))
            for k, circle in seen_extra:
                circles[k] = circle
        touched = regions.ids[np.array([lab == PRODUCT_TOP for lab in labels[:n]], dtype=bool)] if n else regions.ids
        refined = regions.relabelled(new_labels, capture, np.concatenate([touched, np.array(split_ids, np.int64)]))
        pos = {int(r): i for i, r in enumerate(regions.ids)}
        extra = n
        for rid in split_ids:
            if rid not in pos and rid >= int(regions.ids.max(initial=0)) + 1:
                pos[rid] = extra
                extra += 1
        idx = np.array([pos[int(r)] for r in refined.ids], dtype=np.int64)
        out_labels = tuple(labels[i] for i in idx)
        if idx.size:  # a top seen in part: its node is the circle's centre, not its pixels' mean
            partial = np.concatenate([seen_in_part, np.zeros(len(labels) - n, dtype=bool)])
            partial[[k for k, _ in seen_extra]] = True
            partial = partial[idx]
            refined = centred_on_circles(refined, np.where(partial[:, None], circles[idx], np.nan), cam)
        details = {"circle": circles[idx] if idx.size else np.zeros((0, 3)),
                   "area_m2": refined.area_m2,
                   "border_higher_frac": higher[idx] if idx.size else np.zeros(0)}
        return Classification(regions=refined, labels=out_labels, details=details)


class _TopCircle(NamedTuple):
    """A region's product-top circle (u, v, r_px; None: none) and whether only the search across
    dropouts found it (:meth:`AreaCircle._top_circle`)."""

    circle: tuple[float, float, float] | None
    in_part: bool


class _EarlySearch(NamedTuple):
    """An intensity-circle search run ahead: the pixels searched, the window, its input and circles."""

    searched: np.ndarray
    roi: tuple[int, int, int, int]
    search: CircleSearch | None
    found: np.ndarray


def load_window(regions: Regions, support: np.ndarray) -> tuple[int, int, int, int] | None:
    """``(u0, v0, u1, v1)`` bounding the pixels of the regions that are not ``support`` (the
    pallet's load as segmented; exclusive ends), or None when every region is support."""
    keep = np.zeros(int(regions.ids.max(initial=0)) + 1, bool)
    keep[regions.ids[~np.asarray(support, bool)]] = True
    return _bounding_window(np.take(keep, regions.labels))


def _bounding_window(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    """``(u0, v0, u1, v1)`` bounding the true pixels of ``mask`` (exclusive ends), or None."""
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if not rows.size:
        return None
    return int(cols[0]), int(rows[0]), int(cols[-1]) + 1, int(rows[-1]) + 1


def _write_parts(new_labels: np.ndarray, pix: np.ndarray, part: np.ndarray, k_parts: int, next_id: int,
                 split_ids: list[int], rid: int) -> int:
    """Write the parts 1..``k_parts`` of region ``rid`` (its pixels ``pix``) into ``new_labels``
    as new regions ``next_id``.. (part 0, a seam, to no region), recording every changed id in
    ``split_ids``; returns the next free id."""
    flat = new_labels.reshape(-1)
    flat[pix[part == 0]] = 0  # the seam itself belongs to no part
    for k in range(1, k_parts + 1):
        flat[pix[part == k]] = next_id
        split_ids.append(next_id)
        next_id += 1
    split_ids.append(rid)
    return next_id


def border_higher_fraction(capture: Capture, regions: Regions, ring_m: float, step_m: float,
                           min_ring_px: int) -> np.ndarray:
    """Per region, the fraction of a metric ring just outside it that is higher than its plane.

    The region's plane passes through its centroid with its mean normal (towards the camera);
    a valid ring pixel is higher when its signed distance along that normal exceeds ``step_m``.

    Returns
    -------
    (N,) float64 in [0, 1]; NaN when the ring has fewer than ``min_ring_px`` valid pixels.
    """
    return border_height_fractions(capture, regions, ring_m, step_m, min_ring_px)[0]


def border_height_fractions(capture: Capture, regions: Regions, ring_m: float, step_m: float,
                            min_ring_px: int, noise_k: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Per region, the fractions of a metric ring just outside it that are higher and lower than
    its plane by more than ``step_m`` (see :func:`border_higher_fraction`), or by ``noise_k``
    robust standard deviations of the region's own points about its plane when that is more.

    A region's ring is its dilation by an elliptic kernel of radius ``round(ring_m f / z)`` pixels
    minus the region, valid pixels only; all rings of one radius come from one dilation of the
    regions' tiled crops (:func:`_rings`). The noise spread uses an evenly strided sample of at
    most ~800 of the region's pixels.

    Returns
    -------
    higher, lower : (N,) float64 in [0, 1]; NaN when the ring has too few valid pixels.
    """
    n = len(regions)
    out = np.full(n, np.nan)
    low = np.full(n, np.nan)
    cen, nrm = regions.centroid, regions.normal
    fine = np.isfinite(cen).all(axis=1) & np.isfinite(nrm).all(axis=1)
    fine[fine] = cen[fine, 2] > 0
    sel = np.flatnonzero(fine)
    if not sel.size:
        return out, low
    f = float(np.sqrt(capture.camera.fx * capture.camera.fy))
    r_px = np.maximum(1, np.rint(ring_m * f / cen[sel, 2])).astype(np.int64)
    points = capture.points.reshape(-1, 3)

    def fill(part: np.ndarray, radii: np.ndarray) -> None:
        """``out`` and ``low`` of the regions ``part`` (ring radii ``radii``): each region's ring
        and noise are its own, so the regions can be measured in any grouping."""
        if not part.size:
            return
        rings = [_rings(regions, capture.valid, part[radii == r], int(r)) for r in np.unique(radii)]
        pos = np.concatenate([q for q, _ in rings])
        height = _plane_heights(points, np.concatenate([s for _, s in rings]), pos, cen, nrm)
        count = np.bincount(pos, minlength=n)
        decide = np.sort(part[count[part] >= min_ring_px])
        if not decide.size:
            return
        step = np.full(n, float(step_m))
        if noise_k > 0:
            # compare heights in units of the region's own measurement noise (robust spread of
            # its points about its plane), so a noisy consumer sensor does not make a floor look
            # ringed by lower pixels
            own = [regions.pixels(int(rid)) for rid in regions.ids[decide]]
            own = [o[::max(1, o.size // 400)] for o in own]
            seg = np.repeat(decide, [o.size for o in own])
            dist = _plane_heights(points, np.concatenate(own), seg, cen, nrm)
            counts = np.bincount(seg, minlength=n)
            med = segment_medians(dist, seg, counts)
            sigma = MAD_TO_SIGMA * segment_medians(np.abs(dist - med[seg]), seg, counts)
            noise = noise_k * sigma
            step = np.where(noise > step, noise, step)
        out[decide] = np.bincount(pos, weights=height > step[pos], minlength=n)[decide] / count[decide]
        low[decide] = np.bincount(pos, weights=height < -step[pos], minlength=n)[decide] / count[decide]

    # the regions are split into two halves of about equal crop area, one measured on the helper
    # thread (mostly OpenCV and numpy); each fills its own entries of ``out`` and ``low``
    bb = regions.bbox[sel].astype(np.int64)
    crop_area = (bb[:, 2] - bb[:, 0] + 1 + 2 * r_px) * (bb[:, 3] - bb[:, 1] + 1 + 2 * r_px)
    helper = np.zeros(sel.size, bool)
    helper[np.argsort(-crop_area, kind="stable")[1::2]] = True
    other = background(lambda: fill(sel[helper], r_px[helper]))
    fill(sel[~helper], r_px[~helper])
    other.result()
    return out, low


def _plane_heights(points: np.ndarray, idx: np.ndarray, pos: np.ndarray, cen: np.ndarray,
                   nrm: np.ndarray) -> np.ndarray:
    """Signed distances ``(p - cen[pos]) . nrm[pos]`` of the points ``points[idx]``, float64.

    Parameters
    ----------
    points : (P, 3) float32 flat point cloud, metres.
    idx, pos : (M,) point indices and the region position of each.
    cen, nrm : (N, 3) region centroids and unit normals.

    Returns
    -------
    (M,) float64 metres.
    """
    pts = np.take(points, idx, axis=0).astype(np.float64).T
    c, n = np.take(cen, pos, axis=0).T, np.take(nrm, pos, axis=0).T
    return (pts[0] - c[0]) * n[0] + (pts[1] - c[1]) * n[1] + (pts[2] - c[2]) * n[2]


@functools.lru_cache(maxsize=64)
def _ellipse_rectangles(r: int) -> tuple[tuple[int, int], ...]:
    """``(half_width, half_height)`` rectangles whose union is OpenCV's elliptic structuring
    element of size ``2 r + 1`` (its rows are centred runs narrowing away from the middle), so
    dilating by it is the union of a few cheap separable rectangle dilations; empty when the
    element is not such a union."""
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    half = (k.sum(axis=1).astype(np.int64)[r:] - 1) // 2
    rects = tuple((int(wd), int(np.flatnonzero(half >= wd).max())) for wd in np.unique(half[half >= 0]))
    rebuilt = np.zeros_like(k)
    for wd, hd in rects:
        rebuilt[r - hd:r + hd + 1, r - wd:r + wd + 1] = 1
    return rects if np.array_equal(rebuilt, k) else ()


def _rings(regions: Regions, valid: np.ndarray, sel: np.ndarray, r: int) -> tuple[np.ndarray, np.ndarray]:
    """Outer rings of regions ``sel``: the region dilated by the elliptic kernel of radius ``r``
    minus the region, valid pixels only.

    Each region's crop (its bbox grown by ``r``, clipped to the image) is tiled into one canvas
    as wide as the image, in shelves with ``r`` empty pixels between tiles, so that a single
    dilation serves all of them and no tile's dilation reaches another.

    Parameters
    ----------
    valid : (H, W) bool valid pixels.
    sel : (K,) region positions.
    r : ring radius, pixels (>= 1).

    Returns
    -------
    pos, src : (M,) int64 region position and flat image index of each ring pixel.
    """
    h, w = regions.labels.shape
    bb = regions.bbox[sel].astype(np.int64)
    a0, b0 = np.maximum(0, bb[:, 0] - r), np.maximum(0, bb[:, 1] - r)
    tw, th = np.minimum(w, bb[:, 2] + r + 1) - a0, np.minimum(h, bb[:, 3] + r + 1) - b0
    tx, ty = np.zeros_like(tw), np.zeros_like(th)
    x = y = tall = 0
    for k in np.argsort(-th, kind="stable").tolist():  # shelves, tallest first
        if x and x + int(tw[k]) > w:
            x, y, tall = 0, y + tall + r, 0
        tx[k], ty[k] = x, y
        x, tall = x + int(tw[k]) + r, max(tall, int(th[k]))
    mask = np.zeros((y + tall, w), bool)
    owner = np.full(mask.shape, -1, np.int16 if sel.size < 32767 else np.int32)  # tile, -1 in the gaps
    for k, (rid, u, v, x, y, ww, hh) in enumerate(zip(regions.ids[sel].tolist(), a0.tolist(), b0.tolist(),
                                                      tx.tolist(), ty.tolist(), tw.tolist(), th.tolist(), strict=True)):
        np.equal(regions.labels[v:v + hh, u:u + ww], rid, out=mask[y:y + hh, x:x + ww])
        owner[y:y + hh, x:x + ww] = k
    m8 = mask.view(np.uint8)
    rects = _ellipse_rectangles(r)
    if rects:
        grown = np.zeros_like(m8)
        for wd, hd in rects:
            cv2.bitwise_or(grown, cv2.dilate(m8, np.ones((2 * hd + 1, 2 * wd + 1), np.uint8)), dst=grown)
    else:
        grown = cv2.dilate(m8, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))
    xy = cv2.findNonZero(cv2.subtract(grown, m8))
    if xy is None:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    xy = xy.reshape(-1, 2)
    at = xy[:, 1] * np.int32(w) + xy[:, 0]  # the canvas is as wide as the image
    k = owner.reshape(-1)[at]
    at, k = at[k >= 0], k[k >= 0]  # dilations of crops clipped by the image spill into the gaps
    src = at + ((b0 - ty) * w + a0 - tx).astype(np.int32)[k]
    ok = valid.reshape(-1)[src]
    return sel[k[ok]], src[ok].astype(np.int64)


_GROUND_SAMPLE_STRIDE = 4
"""Every 4th pixel in both directions is enough to tell how much of the scene lies below a level."""


_BESIDE_M = 0.15
"""``box_product_split``: product tops this far (centre to centre, beyond the region's own
radius) are looked at."""
_SAME_SIZE = 0.3
"""... they must have the parts' pixel area (at the region's depth) within this fraction ..."""
_LATTICE_TOL = (0.004, 0.05)
"""... and continue the parts' lattice: lie one part spacing (within max(4 mm, 5%) of it, the
surface graph's tolerance) from a part, along a direction in which the parts have that spacing."""
_PARALLEL_DEG = 15.0
_LATTICE_MIN_SHARE = 0.8
"""``box_product_lattice``: this share of a product-scale split's parts must be product tops ..."""
_LATTICE_MIN_PER_CARTON = 3
"""... and there must be this many per carton part (a carton's own flap seam halves it: two)."""


@dataclasses.dataclass
class KnownTops:
    """The product tops known so far in a classification (``box_product_split`` looks among
    them): those of the first pass, then the parts of each split labelled product tops.
    ``centroid`` (M, 3) metres, ``bbox`` (M, 4) ``[u0, v0, u1, v1]`` inclusive, ``pixel_count`` (M,)."""

    centroid: np.ndarray
    bbox: np.ndarray
    pixel_count: np.ndarray

    @classmethod
    def of(cls, regions: Regions, is_top: np.ndarray) -> KnownTops:
        """The regions flagged by ``is_top`` (N,)."""
        return cls(regions.centroid[is_top].astype(np.float64), regions.bbox[is_top].astype(np.float64),
                   regions.pixel_count[is_top].astype(np.float64))

    def add(self, capture: Capture, width: int, pix: np.ndarray, part: np.ndarray, is_top: list[bool]) -> None:
        """Add the parts ``k`` (1-based, ``is_top[k - 1]``) of a split: ``pix`` flat pixel indices
        in an image ``width`` wide, ``part`` 1..k per pixel (0 on a seam)."""
        keep = np.flatnonzero(np.asarray(is_top, dtype=bool)) + 1
        if not keep.size:
            return
        sel = np.isin(part, keep)
        sub, pp = pix[sel], part[sel]
        pts = capture.points.reshape(-1, 3)[sub].astype(np.float64)
        k = int(part.max()) + 1
        count = np.bincount(pp, minlength=k)[keep].astype(np.float64)
        cen = np.stack([np.bincount(pp, weights=pts[:, d], minlength=k)[keep] for d in range(3)], axis=1)
        cen /= np.maximum(count, 1.0)[:, None]
        vv, uu = np.divmod(sub, width)
        box = np.empty((keep.size, 4))
        for j, col in enumerate((uu, vv)):
            lo = np.full(k, np.inf)
            hi = np.full(k, -np.inf)
            np.minimum.at(lo, pp, col)
            np.maximum.at(hi, pp, col)
            box[:, j], box[:, j + 2] = lo[keep], hi[keep]
        self.centroid = np.vstack([self.centroid, cen])
        self.bbox = np.vstack([self.bbox, box])
        self.pixel_count = np.concatenate([self.pixel_count, count])


def tops_beside(tops: KnownTops, regions: Regions, i: int, up: np.ndarray, level_m: float) -> np.ndarray:
    """(M,) bool over ``tops``: the product tops that touch region ``i`` (their bounding box
    within a third of their own width of its box), centred within :data:`_BESIDE_M` of its
    outline (its centre plus its equivalent radius) and within ``level_m`` of its height along
    ``up``: the only tops that can continue a lattice of its parts."""
    c = regions.centroid[i].astype(np.float64)
    if not len(tops.pixel_count) or not np.isfinite(c).all() or c[2] <= 0:
        return np.zeros(len(tops.pixel_count), dtype=bool)
    box, own = tops.bbox, regions.bbox[i].astype(np.float64)
    margin = 0.3 * np.sqrt(tops.pixel_count)
    touching = ((box[:, 0] - margin <= own[2]) & (box[:, 2] + margin >= own[0])
                & (box[:, 1] - margin <= own[3]) & (box[:, 3] + margin >= own[1]))
    d = tops.centroid - c
    reach = _BESIDE_M + np.sqrt(float(regions.area_m2[i]) / np.pi)
    with np.errstate(invalid="ignore"):
        return touching & (np.linalg.norm(d, axis=1) <= reach) & (np.abs(d @ up) <= level_m)


def products_beside(capture: Capture, regions: Regions, i: int, pix: np.ndarray, part: np.ndarray,
                    tops: KnownTops, beside: np.ndarray) -> bool:
    """Whether one of the product tops ``beside`` region ``i`` (a mask over ``tops`` from
    :func:`tops_beside`) is as large as the parts of its split (``pix``: its flat pixel indices,
    ``part``: 1..k per pixel, 0 on a seam) and continues the parts' lattice (see
    :data:`_LATTICE_TOL`): the rest of the pack these products belong to. (A pack segmented whole
    as one box has its neighbours beyond a gap, off its lattice, and stays a box.)"""
    k = int(part.max())
    if k < 2 or not beside.any():
        return False
    size = float(np.median(np.bincount(part, minlength=k + 1)[1:]))
    c = regions.centroid[i].astype(np.float64)
    cj = tops.centroid[beside]
    scaled = tops.pixel_count[beside] * (cj[:, 2] / c[2]) ** 2  # pixels at region i's depth
    cand = np.abs(scaled - size) <= _SAME_SIZE * size
    if not cand.any():
        return False
    pts = capture.points.reshape(-1, 3)[pix].astype(np.float64)
    ok = np.isfinite(pts).all(axis=1) & (part > 0)
    sums = np.stack([np.bincount(part[ok], weights=pts[ok, d], minlength=k + 1) for d in range(3)], axis=1)
    n_ok = np.bincount(part[ok], minlength=k + 1)
    if (n_ok[1:] == 0).any():
        return False
    centres = sums[1:] / n_ok[1:, None]
    inner = centres[None, :, :] - centres[:, None, :]  # [a, b]: part a to part b
    inner_len = np.linalg.norm(inner, axis=2)
    np.fill_diagonal(inner_len, np.inf)
    cos_max = np.cos(np.radians(_PARALLEL_DEG))
    for q in cj[cand]:
        d = np.linalg.norm(centres - q, axis=1)
        a = int(np.argmin(d))
        v = (q - centres[a]) / max(d[a], 1e-12)
        along = (inner[a] @ v) / np.maximum(inner_len[a], 1e-12)  # cosine, per other part
        par = (np.abs(along) >= cos_max) & np.isfinite(inner_len[a])
        if not par.any():
            continue
        spacing = float(inner_len[a][par].min())
        if abs(d[a] - spacing) <= max(_LATTICE_TOL[0], _LATTICE_TOL[1] * spacing):
            return True
    return False


def product_lattice(capture: Capture, regions: Regions, i: int, cartons: tuple[np.ndarray, np.ndarray],
                    rule: SeamRule, f: float, p: AreaCircle.Params) -> tuple[np.ndarray, np.ndarray, list[str]] | None:
    """``(pixels, part, labels)`` of box region ``i`` split at product scale with ``rule`` (its flat
    pixel indices, part 1..k per pixel, a label per part), when its carton split ``cartons``
    (pixels and carton part 1..K per pixel) goes on at product scale: the first carton alone
    splits into at least :data:`_LATTICE_MIN_PER_CARTON` parts (else it is one carton, and nothing
    more is tried), the whole region into that many per carton, and :data:`_LATTICE_MIN_SHARE` of the parts are product
    tops: rectangles with sides within ``rect_min_side_m``..``rect_max_side_m`` and less metric
    area than ``box_min_area_m2``. Those parts are labelled product tops, the others (a block the
    seams left whole, a torn part) noise. Else None (``box_product_lattice``)."""
    n_cartons = int(cartons[1].max())
    z = float(regions.centroid[i, 2])
    first = split_pixels(capture, regions.labels.shape, cartons[0][cartons[1] == 1], f / z, rule)
    if first is None or int(first.max()) < _LATTICE_MIN_PER_CARTON:
        return None
    parts = split_at_seams(capture, regions, int(regions.ids[i]), rule, f)
    if parts is None:
        return None
    pix, part = parts
    k = int(part.max())
    if k < _LATTICE_MIN_PER_CARTON * n_cartons:
        return None
    count = np.bincount(part, minlength=k + 1)[1:]
    area_per_px = float(regions.area_m2[i]) / max(int(regions.pixel_count[i]), 1)
    ok = [bool(small) and rect for small, rect in
          zip(count * area_per_px < p.box_min_area_m2, part_rectangles(regions, i, pix, part, f, p), strict=True)]
    if sum(ok) < _LATTICE_MIN_SHARE * k:
        return None
    return pix, part, [PRODUCT_TOP if good else NOISE for good in ok]


def part_rectangles(regions: Regions, i: int, pix: np.ndarray, part: np.ndarray, f: float,
                    p: AreaCircle.Params) -> list[bool]:
    """Per part 1..k of a split of region ``i`` (``pix`` its flat pixel indices, ``part`` 1..k per
    pixel, 0 on a seam): whether it is a rectangular product top at the region's depth (sides
    within ``rect_min_side_m``..``rect_max_side_m``, :func:`pixels_are_rectangle`)."""
    z = float(regions.centroid[i, 2])
    side_px = (p.rect_min_side_m * f / z, p.rect_max_side_m * f / z)
    k = int(part.max())
    order = np.argsort(part, kind="stable")  # each part's pixels, in their original order
    ends = np.cumsum(np.bincount(part, minlength=k + 1))
    return [pixels_are_rectangle(regions.labels.shape, pix[order[ends[j - 1]:ends[j]]], side_px, p.rect_max_aspect,
                                 p.rect_min_fill) for j in range(1, k + 1)]


_NOISE_FACE_PX = 500
"""Pixels (evenly strided) of each large face that measure the sensor's noise."""
_NOISE_REGION_PX = 1000
"""Pixels (evenly strided) of each small region whose height spread is measured."""


def noise_level(capture: Capture, regions: Regions, select: np.ndarray, faces: np.ndarray, up: np.ndarray,
                k: float) -> np.ndarray:
    """(N,) bool: the regions ``select`` whose heights along ``up`` spread less than ``k`` times
    the sensor's noise, the median scatter of the large ``faces`` about their own planes
    (:mod:`framework.region_planes`; at most ~500 evenly strided pixels of each face
    and ~1000 of each region).
    All False when no face gives a noise."""
    out = np.zeros(len(regions), dtype=bool)
    sel, big = np.flatnonzero(select), np.flatnonzero(faces)
    if not sel.size or not big.size:
        return out
    pts = capture.points.reshape(-1, 3)
    faces_px = [regions.pixels(int(rid)) for rid in regions.ids[big]]
    faces_px = [r[::max(1, r.size // _NOISE_FACE_PX)] for r in faces_px]
    scatter = plane_scatters(pts, np.concatenate(faces_px), np.array([r.size for r in faces_px]))
    if not np.isfinite(scatter).any():
        return out
    noise = float(np.nanmedian(scatter))
    runs = [regions.pixels(int(rid)) for rid in regions.ids[sel]]
    runs = [r[::max(1, r.size // _NOISE_REGION_PX)] for r in runs]
    spread = height_spreads(pts, np.concatenate(runs), np.array([r.size for r in runs]), up)
    out[sel] = np.nan_to_num(spread, nan=np.inf) < k * noise
    return out


def up_direction(regions: Regions, max_tilt_deg: float,
                 outside: tuple[np.ndarray, float] | None = None) -> np.ndarray:
    """(3,) unit "up" of the scene (:func:`framework.geometry.scene_up`) from the regions (and the
    floor outside a work-area crop, ``Capture.outside_ground``)."""
    return scene_up(regions.normal, regions.area_m2, max_tilt_deg, outside)


def ground_height(heights: np.ndarray, area: np.ndarray, horizontal: np.ndarray, lower: np.ndarray,
                  p: AreaCircle.Params, point_heights: np.ndarray | None = None) -> float | None:
    """Height (along "up") of the ground the pallet stands on, or None when it is not seen.

    The ground is the lowest roughly horizontal region of at least ``ground_min_area_m2`` with
    nothing lower around it (at most ``ground_max_lower_frac`` of its border ring is lower):
    nothing is below a floor, while every item top or deck board has gaps or edges dropping
    below it. Without such a region (a close view that shows only item tops) there is none.
    With ``point_heights`` (heights of a sample of all measured points), a candidate with more
    than ``ground_max_below_frac`` of them lower than it by ``support_level_tol_m`` is no ground
    (a large carton top on a floor the sensor sees only in pieces): the ground is then the
    lowest level that holds ``ground_min_points_frac`` of the points (:func:`lowest_dense_level`).
    """
    cand = horizontal & (area >= p.ground_min_area_m2) & np.isfinite(heights) \
        & (np.nan_to_num(lower, nan=0.0) <= p.ground_max_lower_frac)
    if not cand.any():
        return None
    lowest_any = float(np.nanmin(np.where(horizontal & (area >= p.ground_min_area_m2), heights, np.nan)))
    g = float(heights[cand].min())
    if point_heights is not None and point_heights.size and \
            float(np.mean(point_heights < g - p.support_level_tol_m)) > p.ground_max_below_frac:
        return lowest_dense_level(point_heights, p.support_level_tol_m, p.ground_min_points_frac)
    # the ground must be the lowest large horizontal surface there is
    return g if g <= lowest_any + p.support_level_tol_m else None


def lowest_dense_level(heights: np.ndarray, tol_m: float, min_frac: float) -> float | None:
    """Median height of the lowest ``tol_m``-wide level holding at least ``min_frac`` of
    ``heights`` (a floor seen in pieces), or None when no level is that dense."""
    h = np.sort(heights[np.isfinite(heights)])
    if h.size == 0:
        return None
    need = max(1, int(np.ceil(min_frac * h.size)))
    # points within tol_m above each point: the first point that starts a dense enough level
    count = np.searchsorted(h, h + tol_m, side="right") - np.arange(h.size)
    dense = np.flatnonzero(count >= need)
    if dense.size == 0:
        return None
    lo = int(dense[0])
    return float(np.median(h[lo:lo + int(count[lo])]))


def support_mask(regions: Regions, higher: np.ndarray, lower: np.ndarray, p: AreaCircle.Params,
                 points: np.ndarray | None = None, outside: tuple[np.ndarray, float] | None = None,
                 is_circle: Callable[[int], bool] | None = None) -> np.ndarray:
    """Which regions are support (see the module docstring): everything within
    ``support_level_span_m`` of the ground (floor, pallet deck and blocks, stray returns on
    them) when the ground is seen; regions overlooked along most of their border in any case.

    Parameters
    ----------
    regions : the segmentation (N regions).
    higher, lower : (N,) fractions of each region's outer ring higher / lower than it (NaN = undecided).
    points : optional (H, W, 3) point cloud; a strided sample of it checks that nothing much is
        below the ground (:func:`ground_height`).
    outside : the floor outside a work-area crop, which votes for the scene's up.
    is_circle : with ``support_span_spares_tops``, whether region ``i`` (a position) is outlined
        by a circle of product-top radius; :func:`tops_in_span` candidates that are stay off support.

    Returns
    -------
    (N,) bool.
    """
    by_border = np.nan_to_num(higher, nan=0.0) > p.support_higher_frac
    if not len(regions):
        return by_border
    up = up_direction(regions, p.support_max_tilt_deg, outside)
    heights = regions.centroid @ up
    horizontal = np.nan_to_num(regions.normal @ up) >= np.cos(np.radians(p.support_max_tilt_deg))
    point_heights = None
    if points is not None:
        sample = points[::_GROUND_SAMPLE_STRIDE, ::_GROUND_SAMPLE_STRIDE].reshape(-1, 3)
        sample = sample[np.isfinite(sample).all(axis=1)]
        point_heights = sample.astype(np.float64) @ up
    ground = ground_height(heights, regions.area_m2, horizontal, lower, p, point_heights)
    if ground is None:
        return by_border
    above = np.nan_to_num(heights - ground, nan=np.inf)
    in_span = above <= p.support_level_span_m
    if p.support_span_spares_tops and is_circle is not None:
        cand = np.flatnonzero(tops_in_span(regions.area_m2, higher, lower, above, in_span, p))
        tops = cand[[is_circle(int(i)) for i in cand]] if cand.size else cand
        if tops.size:  # ... unless at a support level: the deck seen in pieces (grain cuts round ones)
            level = in_span & horizontal
            level[tops] = False
            near = np.abs(heights[tops, None] - heights[None, level]) <= p.support_level_tol_m
            at_level = near.astype(np.float64) @ regions.area_m2[level] >= p.ground_min_area_m2
            in_span[tops[~at_level]] = False
    return by_border | in_span


def tops_in_span(area: np.ndarray, higher: np.ndarray, lower: np.ndarray, above: np.ndarray,
                 in_span: np.ndarray, p: AreaCircle.Params) -> np.ndarray:
    """(N,) bool: regions in the support span that may be product tops standing on the ground:
    smaller than a box, farther than ``support_level_tol_m`` above the ground, with their border
    dropping below them (``product_min_lower_frac``) and almost nowhere higher
    (``span_top_max_higher_frac``). :func:`support_mask` keeps those outlined by a circle off
    support unless they lie at a support level: within ``support_level_tol_m`` of the height of
    at least ``ground_min_area_m2`` of the other horizontal regions in the span.

    The span sweeps up the pallet when the ground is the floor. In a close view that shows no
    floor the ground is the pallet's deck, and the lids of cans standing on it lie within the
    span with nothing higher around them and little else at their height. The pallet's deck
    seen in pieces (wood grain can cut round ones) is a level of many pieces; the deck seen in
    the gaps between items on it is overlooked by those items.
    """
    stands_out = np.nan_to_num(lower, nan=0.0) >= p.product_min_lower_frac
    overlooked = np.nan_to_num(higher, nan=1.0) > p.span_top_max_higher_frac
    return in_span & (area < p.box_min_area_m2) & (above > p.support_level_tol_m) & stands_out & ~overlooked


def _filled_crop(regions: Regions, rid: int, pad: int) -> tuple[np.ndarray, np.ndarray, int, int]:
    """Region ``rid``'s mask on a padded crop, and the same with its holes filled.

    Returns
    -------
    mask, filled : (h, w) uint8 0/255; u0, v0 : crop origin in the image.
    """
    i = regions.index_of[rid]
    hh, ww = regions.labels.shape
    u0, v0, u1, v1 = (int(x) for x in regions.bbox[i])
    a0, b0 = max(0, u0 - pad), max(0, v0 - pad)
    a1, b1 = min(ww, u1 + pad + 1), min(hh, v1 + pad + 1)
    mask = np.where(regions.labels[b0:b1, a0:a1] == rid, 255, 0).astype(np.uint8)
    return mask, hole_filled(mask), a0, b0


def hough_candidates(filled: np.ndarray, radius_px: tuple[float, float]) -> list[tuple[float, float, float]]:
    """Up to 5 Hough circles (cx, cy, r) of a hole-filled mask within the radius range (px)."""
    rmin, rmax = radius_px
    if max(filled.shape) < 2 * rmin:
        return []
    blurred = cv2.GaussianBlur(filled, (5, 5), 1.0)
    min_r, max_r = max(1, int(np.floor(rmin))), max(2, int(np.ceil(rmax)))
    votes = max(6, int(0.25 * 2.0 * np.pi * max(rmin, 2.0)))
    found = cv2.HoughCircles(blurred, cv2.HOUGH_GRADIENT, dp=1, minDist=max(2.0, rmin),
                             param1=100, param2=votes, minRadius=min_r, maxRadius=max_r)
    if found is None:
        return []
    return [tuple(float(x) for x in c) for c in np.asarray(found).reshape(-1, 3)[:5]]


def first_supported(candidates: list[tuple[float, float, float]], filled: np.ndarray, outline_dist: np.ndarray,
                    radius_px: tuple[float, float], tol_px: float, min_edge_support: float, min_coverage: float,
                    unknown: np.ndarray | None = None) -> tuple[float, float, float] | None:
    """The first candidate circle in the radius range that :func:`circle_evidence` accepts."""
    for cx, cy, r in candidates:
        if not radius_px[0] <= r <= radius_px[1]:
            continue
        support, coverage = circle_evidence(filled, outline_dist, (cx, cy, r), tol_px, unknown)
        if support >= min_edge_support and coverage >= min_coverage:
            return cx, cy, r
    return None


def fit_circle_lsq(xy: np.ndarray) -> tuple[float, float, float] | None:
    """Algebraic (Kasa) least-squares circle through points.

    Parameters
    ----------
    xy : (M, 2) float points (pixels).

    Returns
    -------
    (cx, cy, r) or None when degenerate (fewer than 3 points, collinear).
    """
    if xy.shape[0] < 3:
        return None
    # the normal equations of the fit, in coordinates centred on the points' mean (well
    # conditioned); a singular system (collinear or repeated points) has no circle
    mean = xy.astype(np.float64).mean(axis=0)
    x, y = xy[:, 0] - mean[0], xy[:, 1] - mean[1]
    a = np.stack([x, y, np.ones_like(x)], axis=1)
    b = x * x + y * y
    try:
        sol = np.linalg.solve(a.T @ a, a.T @ b)
    except np.linalg.LinAlgError:
        return None  # collinear points (or all one point): no circle
    cx, cy = sol[0] / 2.0, sol[1] / 2.0
    r2 = sol[2] + cx * cx + cy * cy
    if not np.isfinite(r2) or r2 <= 0:
        return None
    return float(cx + mean[0]), float(cy + mean[1]), float(np.sqrt(r2))


def find_circle(regions: Regions, rid: int, radius_px: tuple[float, float], tol_px: float,
                min_edge_support: float, min_coverage: float) -> tuple[float, float, float] | None:
    """The circle outlining region ``rid`` (Hough on the hole-filled mask, LSQ fallback).

    Parameters
    ----------
    radius_px : (min, max) radius in pixels at the region's depth.
    tol_px : outline tolerance in pixels.

    Returns
    -------
    (u, v, r_px) in image pixels, or None.
    """
    pad = max(3, int(np.ceil(tol_px)) + 2)
    _, filled, a0, b0 = _filled_crop(regions, rid, pad)
    found = outline_distance(filled)
    if found is None:
        return None
    outline, outline_dist = found
    circle = first_supported(hough_candidates(filled, radius_px), filled, outline_dist, radius_px, tol_px,
                             min_edge_support, min_coverage)
    if circle is None:  # the least-squares circle through the outline is the last candidate
        lsq = fit_circle_lsq(outline.astype(np.float64))
        circle = None if lsq is None else first_supported([lsq], filled, outline_dist, radius_px, tol_px,
                                                          min_edge_support, min_coverage)
    return None if circle is None else (circle[0] + a0, circle[1] + b0, circle[2])


def find_circle_with_dropouts(regions: Regions, rid: int, valid: np.ndarray, radius_px: tuple[float, float],
                              tol_px: float, min_edge_support: float, min_coverage: float
                              ) -> tuple[float, float, float] | None:
    """The circle of a product top that the sensor saw only in part (a specular lid, a dark cap):
    like :func:`find_circle`, but pixels without depth next to the region are unknown rather
    than outside it.

    Candidates are a least-squares circle through the region's outline points away from
    dropouts (the rim the sensor saw), then Hough circles of the region; a candidate must be
    supported by ``min_edge_support`` of its observed circumference and cover ``min_coverage``
    of its disc with region or unknown pixels, with at least half of its circumference observed
    and 35% of its disc region (:func:`circle_evidence`).

    Parameters
    ----------
    valid : (H, W) bool, pixels with depth.
    radius_px, tol_px : as in :func:`find_circle`.

    Returns
    -------
    (u, v, r_px) in image pixels, or None (also when the region does not border dropouts).
    """
    rmax = radius_px[1]
    pad = max(3, int(np.ceil(2 * rmax)) + 2)
    _, filled, a0, b0 = _filled_crop(regions, rid, pad)
    h, w = filled.shape
    reach = 2 * int(np.ceil(rmax)) + 1
    near = cv2.dilate(filled, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (reach, reach))) > 0
    unknown = near & ~valid[b0:b0 + h, a0:a0 + w]
    touching = cv2.dilate(filled, np.ones((3, 3), np.uint8)) > 0
    if not (unknown & touching).any():
        return None
    found = outline_distance(filled)
    if found is None:
        return None
    outline, outline_dist = found
    near_unknown = cv2.dilate(unknown.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    rim = outline[~near_unknown[outline[:, 1], outline[:, 0]]]
    lsq = fit_circle_lsq(rim.astype(np.float64)) if len(rim) >= 8 else None
    candidates = ([lsq] if lsq is not None else []) + hough_candidates(filled, radius_px)
    circle = first_supported(candidates, filled, outline_dist, radius_px, tol_px, min_edge_support, min_coverage,
                             unknown)
    return None if circle is None else (circle[0] + a0, circle[1] + b0, circle[2])


def centred_on_circles(regions: Regions, circles: np.ndarray, camera: Camera) -> Regions:
    """``regions`` with the centroid of every region that has a circle moved to the circle's
    centre: the camera ray through the circle centre, cut with the plane through the region's
    centroid along its normal.

    Parameters
    ----------
    circles : (N, 3) u, v, r_px per region (NaN rows: no circle, centroid kept).
    """
    has = np.isfinite(circles[:, 0]) & np.isfinite(regions.centroid).all(axis=1) \
        & np.isfinite(regions.normal).all(axis=1)
    if not has.any():
        return regions
    rays = np.stack([(circles[has, 0] - camera.cx) / camera.fx, (circles[has, 1] - camera.cy) / camera.fy,
                     np.ones(int(has.sum()))], axis=1)
    n, c = regions.normal[has], regions.centroid[has]
    denom = np.einsum("ij,ij->i", rays, n)
    t = np.einsum("ij,ij->i", c, n) / np.where(np.abs(denom) > 1e-9, denom, np.nan)
    moved = rays * t[:, None]
    ok = np.isfinite(moved).all(axis=1)
    centroid = regions.centroid.copy()
    rows = np.nonzero(has)[0][ok]
    centroid[rows] = moved[ok]
    return regions.with_stats(centroid=centroid)


def circle_share(regions: Regions, rid: int, circle: tuple[float, float, float], tol_px: float) -> float:
    """Fraction of region ``rid``'s pixels within ``tol_px`` of the disc ``circle`` (u, v, r_px)."""
    vv, uu = np.divmod(regions.pixels(rid), regions.labels.shape[1])
    if vv.size == 0:
        return 0.0
    u, v, r = circle
    return float(np.count_nonzero(np.hypot(uu - u, vv - v) <= r + tol_px)) / vv.size


def is_rectangular(regions: Regions, rid: int, side_px: tuple[float, float], max_aspect: float,
                   min_fill: float) -> bool:
    """Whether region ``rid`` (holes filled) is a filled rectangle with sides in ``side_px``.

    Parameters
    ----------
    side_px : (min, max) side length in pixels at the region's depth.
    max_aspect : largest long / short side ratio.
    min_fill : smallest region area / minimum-area-rectangle area.
    """
    _, filled, _, _ = _filled_crop(regions, rid, 2)
    return is_filled_rectangle(filled, side_px, max_aspect, min_fill)


def pixels_are_rectangle(shape: tuple[int, int], pix: np.ndarray, side_px: tuple[float, float],
                         max_aspect: float, min_fill: float) -> bool:
    """:func:`is_rectangular` for a set of flat pixel indices ``pix`` in an image of ``shape``
    (False when there are none)."""
    if pix.size == 0:
        return False
    vv, uu = np.divmod(pix, shape[1])
    mask = np.zeros((int(vv.max() - vv.min()) + 5, int(uu.max() - uu.min()) + 5), np.uint8)
    mask[vv - vv.min() + 2, uu - uu.min() + 2] = 255
    return is_filled_rectangle(hole_filled(mask), side_px, max_aspect, min_fill)


def is_filled_rectangle(filled: np.ndarray, side_px: tuple[float, float], max_aspect: float,
                        min_fill: float) -> bool:
    """Whether the largest blob of a (h, w) uint8 0/255 hole-filled mask is a filled rectangle
    with sides in ``side_px``, aspect at most ``max_aspect`` and fill at least ``min_fill``."""
    contours, _ = cv2.findContours(filled, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return False
    outline = max(contours, key=cv2.contourArea)
    (_, _), (a, b), _ = cv2.minAreaRect(outline)
    short, long_ = sorted((a + 1.0, b + 1.0))  # outline runs through the border pixel centres
    if not (side_px[0] <= short and long_ <= side_px[1] and long_ <= max_aspect * short):
        return False
    return float(np.count_nonzero(filled)) / (short * long_) >= min_fill


def tops_below_tops(circles: np.ndarray, heights: np.ndarray, labels: list[str], step_m: float) -> np.ndarray:
    """(N,) bool: product tops whose circle encloses the circle of a product top at least
    ``step_m`` higher (nothing of a product is above its top: the enclosing ring is a lower
    part of the product whose top it encloses, e.g. a bottle's shoulder around its cap).

    Parameters
    ----------
    circles : (N, 3) u, v, r_px in the image (NaN where none).
    heights : (N,) region heights along "up", metres.
    labels : N labels; only ``product_top`` regions with a circle take part.
    """
    top = np.array([lab == PRODUCT_TOP for lab in labels], bool) & np.isfinite(circles[:, 2]) & np.isfinite(heights)
    idx = np.flatnonzero(top)
    out = np.zeros(len(labels), dtype=bool)
    if idx.size < 2:
        return out
    c, h = circles[idx], heights[idx]
    d = np.hypot(c[:, None, 0] - c[None, :, 0], c[:, None, 1] - c[None, :, 1])  # [a, b] centre distance, px
    encloses = d + c[None, :, 2] <= c[:, None, 2]  # [a, b]: b's circle lies inside a's
    higher = h[None, :] - h[:, None] >= step_m  # [a, b]: b is at least step_m above a
    np.fill_diagonal(encloses, False)
    out[idx[(encloses & higher).any(axis=1)]] = True
    return out


def refine_product_tops(regions: Regions, labels: list[str], circles: np.ndarray,
                        concentric_px: np.ndarray) -> np.ndarray:
    """Keep only the in-circle pixels of product tops; merge concentric product tops.

    A merged inner region's pixels inside the outer circle take the outer region's id; regions
    left without pixels disappear when the label image is turned into regions again.

    Parameters
    ----------
    regions : N regions.
    labels : N labels.
    circles : (N, 3) u, v, r_px (NaN where none).
    concentric_px : (N,) centre distance (px) under which two circles are concentric.

    Returns
    -------
    (H, W) int32 label image.
    """
    new = regions.labels.copy()
    h, w = new.shape
    prod = np.array([lab == PRODUCT_TOP for lab in labels], bool) & np.isfinite(circles[:, 2])
    order = np.nonzero(prod)[0]  # rectangular product tops (no circle) are kept whole
    # inner circles into outer ones: larger radius first
    order = order[np.argsort(-circles[order, 2], kind="stable")]
    c = circles[order]
    d = np.hypot(c[:, None, 0] - c[None, :, 0], c[:, None, 1] - c[None, :, 1])  # (M, M) centre distances px
    tol = concentric_px[order][:, None]
    inner = (d <= tol) & (d + c[None, :, 2] <= c[:, None, 2] + tol)  # [a, b]: b lies concentric inside a
    owner = order.copy()  # owner[k]: position of the region whose circle order[k]'s pixels are cut to
    for k in range(order.size):
        if owner[k] == order[k]:
            later = np.arange(k + 1, order.size)
            later = later[(owner[later] == order[later]) & inner[k, later]]
            owner[later] = order[k]
    if not order.size:
        return new
    parts = [regions.pixels(int(regions.ids[b])) for b in order]
    pix = np.concatenate(parts)
    counts = np.array([part.size for part in parts], np.int64)
    radius2 = np.repeat([(circles[a, 2] + 0.5) ** 2 for a in owner], counts)
    a_px = np.repeat(owner, counts)
    vv, uu = np.divmod(pix, w)
    inside = (uu - circles[a_px, 0]) ** 2 + (vv - circles[a_px, 1]) ** 2 <= radius2
    flat = new.reshape(-1)
    flat[pix[~inside]] = 0
    merged = inside & (a_px != np.repeat(order, counts))
    flat[pix[merged]] = regions.ids[a_px[merged]]
    return new


def is_curved(capture: Capture, regions: Regions, rid: int, p: AreaCircle.Params) -> bool:
    """Whether region ``rid``'s normals turn more than ``p.curved_min_deg`` further across than
    along (see :func:`normal_spreads_deg`), after averaging over ``p.curved_smooth_m``."""
    z = float(regions.centroid[regions.index_of[rid], 2])
    if not np.isfinite(z) or z <= 0:
        return False
    f = float(np.sqrt(capture.camera.fx * capture.camera.fy))
    smooth_px = max(1, int(round(p.curved_smooth_m * f / z))) | 1
    across, along = normal_spreads_deg(region_normals(capture, regions, rid, NORMAL_REACH_PX, smooth_px))
    return across - along > p.curved_min_deg


def region_normals(capture: Capture, regions: Regions, rid: int, margin_px: int, smooth_px: int) -> np.ndarray:
    """Normals of region ``rid`` at its pixels farther than ``margin_px`` from any measured pixel
    of another surface (whose points the capture's normals there mixed in; dropouts do not count,
    so a speckled region keeps its inside), all its pixels when none is that far; each the mean
    of the region's own normals in a ``smooth_px`` square window.

    Returns
    -------
    (M, 3) float32 unit normals towards the camera (NaN where the window held none).
    """
    i = regions.index_of[rid]
    hh, ww = regions.labels.shape
    u0, v0, u1, v1 = (int(x) for x in regions.bbox[i])
    a0, b0 = max(0, u0 - margin_px), max(0, v0 - margin_px)
    a1, b1 = min(ww, u1 + margin_px + 1), min(hh, v1 + margin_px + 1)
    lab = regions.labels[b0:b1, a0:a1]
    mask = lab == rid
    nrm = capture.normals[b0:b1, a0:a1]
    ok = mask & np.isfinite(nrm).all(axis=2)
    mean = masked_box_filter(nrm, ok, smooth_px) if smooth_px > 1 else np.where(ok[..., None], nrm, np.nan)
    foreign = (capture.valid[b0:b1, a0:a1] & ~mask).astype(np.uint8)
    k = 2 * margin_px + 1
    inner = mask & ~cv2.dilate(foreign, np.ones((k, k), np.uint8)).astype(bool)
    out = mean[inner if inner.any() else mask]
    with np.errstate(invalid="ignore", divide="ignore"):
        return out / np.linalg.norm(out, axis=1, keepdims=True)


def normal_spreads_deg(normals: np.ndarray) -> tuple[float, float]:
    """How far a region's surface normals turn across it and along it, in degrees.

    Each normal's angle from the mean normal is measured in the plane of the mean normal and the
    direction the normals vary most in (the top eigenvector of their tangential scatter: across
    the axis for a cylinder), and likewise for the perpendicular direction (along the axis); a
    spread is the difference of the ``SPREAD_PERCENTILES`` of those angles. A cylinder turns
    across only; a dome and isotropic noise turn as much both ways.

    Parameters
    ----------
    normals : (N, 3) float unit normals; rows with NaN are ignored.

    Returns
    -------
    (across, along) in degrees, across >= along >= 0 up to percentile noise; (0, 0) with fewer
    than 3 finite normals.
    """
    n = np.asarray(normals, dtype=np.float64)
    n = n[np.isfinite(n).all(axis=1)]
    if len(n) < 3:
        return 0.0, 0.0
    mean = n.mean(axis=0)
    norm = float(np.linalg.norm(mean))
    if norm < 1e-9:
        return 180.0, 180.0  # normals all around: no direction to tell
    mean /= norm
    tangential = n - np.outer(n @ mean, mean)
    _, vecs = np.linalg.eigh(tangential.T @ tangential)
    spreads = []
    for k in (-1, -2):  # the largest, then the middle eigenvector
        d = vecs[:, k] - (vecs[:, k] @ mean) * mean
        d /= max(float(np.linalg.norm(d)), 1e-12)
        lo, hi = np.percentile(np.degrees(np.arctan2(n @ d, n @ mean)), SPREAD_PERCENTILES)
        spreads.append(float(hi - lo))
    return spreads[0], spreads[1]


@hookimpl
def depal_register_stages(registry) -> None:
    registry.add(AreaCircle)
