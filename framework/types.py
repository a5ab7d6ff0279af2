"""The data that flows between stages. All lengths are metres, all poses 4x4
``camera_from_item`` matrices in OpenCV's camera frame (x right, y down, z forward)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from functools import cached_property, lru_cache
from typing import Any, Literal

import cv2
import numpy as np

from framework import geometry
from framework.parallel import background

ItemKind = Literal["box", "shrink_wrap"]
ITEM_KINDS: tuple[str, ...] = ("box", "shrink_wrap")


@dataclass(frozen=True)
class Camera:
    """Pinhole intrinsics; pixel (u, v) has its centre at integer coordinates (OpenCV)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @property
    def K(self) -> np.ndarray:
        """(3, 3) float64 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def project(self, points: np.ndarray) -> np.ndarray:
        """Project (N, 3) camera-frame points to (N, 2) pixel coordinates (u, v)."""
        p = np.asarray(points, dtype=np.float64)
        z = p[:, 2]
        return np.stack([self.fx * p[:, 0] / z + self.cx, self.fy * p[:, 1] / z + self.cy], axis=1)

    def unproject_depth(self, depth: np.ndarray) -> np.ndarray:
        """(H, W) z-depth in metres (NaN or 0 = none) to an (H, W, 3) float32 point map."""
        h, w = depth.shape
        u = (np.arange(w, dtype=np.float32) - np.float32(self.cx)) / np.float32(self.fx)
        v = (np.arange(h, dtype=np.float32) - np.float32(self.cy)) / np.float32(self.fy)
        z = np.where(np.isfinite(depth) & (depth > 0), depth, np.nan).astype(np.float32)
        pts = np.empty((h, w, 3), dtype=np.float32)
        pts[..., 0] = u[None, :] * z
        pts[..., 1] = v[:, None] * z
        pts[..., 2] = z
        return pts

    def to_json(self) -> dict[str, Any]:
        return {"width": self.width, "height": self.height, "fx": self.fx, "fy": self.fy,
                "cx": self.cx, "cy": self.cy}


@dataclass(frozen=True, eq=False)
class Capture:
    """One top-down capture.

    ``intensity`` is (H, W) float32 in [0, 1]; ``points`` is (H, W, 3) float32 metres in the
    camera frame with NaN where nothing was measured. Derived per-capture geometry (validity,
    normals, per-pixel metric area) is computed once, on first use, and shared by all stages.
    """

    intensity: np.ndarray
    points: np.ndarray
    camera: Camera
    name: str = "capture"
    source: str | None = None
    origin: tuple[int, int] = (0, 0)
    """(row, column) of this capture's pixel (0, 0) in the image it was cropped from."""
    parent: Capture | None = None
    """The whole view this capture was cropped from (None when it is the whole view): image-wide
    statistics, such as the sensor's noise, are of the view, not of the crop."""
    outside_ground: tuple[np.ndarray, float] | None = None
    """(unit normal towards the camera, metric area m^2) of the floor of the whole view outside
    this crop, which view-wide statistics such as the scene's up direction count; None for a
    capture that is the whole view."""

    @cached_property
    def valid(self) -> np.ndarray:
        """(H, W) bool: pixels with a finite measurement."""
        return geometry.valid_mask(self.points)

    def valid_at(self, rows: slice, cols: slice) -> np.ndarray:
        """:attr:`valid` at ``[rows, cols]`` (e.g. every 4th pixel), without computing the whole
        map when it is not known yet."""
        if "valid" in self.__dict__:
            return self.valid[rows, cols]
        return geometry.valid_mask(np.ascontiguousarray(self.points[rows, cols]))

    @cached_property
    def filled_planes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The x, y, z planes (H, W) float32 of ``points`` with 0 at invalid pixels: the
        input of the normalised box filters (normals, curvature)."""
        return geometry.filled_planes(self.points, self.valid)

    @cached_property
    def normal_planes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The x, y, z components (H, W) float32 of :attr:`normals`, one plane each (the input
        of per-component filters, without splitting the merged array again)."""
        return geometry.normal_planes_from_points(self.points, self.valid, planes=self.filled_planes)

    @cached_property
    def normals(self) -> np.ndarray:
        """(H, W, 3) float32 unit normals towards the camera, NaN where unknown."""
        return cv2.merge(list(self.normal_planes))

    @cached_property
    def pixel_area_m2(self) -> np.ndarray:
        """(H, W) float32 projected metric area of each pixel, ``z^2 / (fx fy)`` (0 where
        invalid); region areas correct it for the region's tilt."""
        return geometry.pixel_area_m2(self.points, self.camera.fx, self.camera.fy, z_filled=self.filled_planes[2])

    @property
    def shape(self) -> tuple[int, int]:
        return self.intensity.shape[0], self.intensity.shape[1]

    @property
    def view(self) -> Capture:
        """The whole view: :attr:`parent`, or this capture when it is not a crop."""
        return self.parent if self.parent is not None else self

    def cropped(self, row0: int, row1: int, col0: int, col1: int,
                outside_ground: tuple[np.ndarray, float] | None = None) -> Capture:
        """The rows ``row0:row1`` and columns ``col0:col1`` as a capture of their own: the
        principal point moves with the crop, so every pixel keeps its ray and 3D point, and
        ``origin`` and ``parent`` say where it lies in which view."""
        h, w = self.shape
        if not (0 <= row0 < row1 <= h and 0 <= col0 < col1 <= w):
            raise ValueError(f"crop rows {row0}:{row1}, columns {col0}:{col1} outside the {w}x{h} image")
        cam = replace(self.camera, width=col1 - col0, height=row1 - row0, cx=self.camera.cx - col0,
                      cy=self.camera.cy - row0)
        return Capture(np.ascontiguousarray(self.intensity[row0:row1, col0:col1]),
                       np.ascontiguousarray(self.points[row0:row1, col0:col1]), cam, name=self.name,
                       source=self.source, origin=(self.origin[0] + row0, self.origin[1] + col0),
                       parent=self.view, outside_ground=outside_ground)


@dataclass(frozen=True, eq=False)
class Regions:
    """A segmentation: an int32 label image (0 = no region) and vectorised per-region stats.

    Arrays indexed by position ``i`` describe region ``ids[i]``. ``debug`` holds optional
    arrays for inspection (e.g. the edge map) that observers may render.
    """

    labels: np.ndarray
    ids: np.ndarray
    pixel_count: np.ndarray
    area_m2: np.ndarray
    centroid: np.ndarray
    normal: np.ndarray
    bbox: np.ndarray
    debug: Mapping[str, np.ndarray] = field(default_factory=dict)

    @classmethod
    def from_labels(cls, labels: np.ndarray, capture: Capture,
                    debug: Mapping[str, np.ndarray] | None = None) -> Regions:
        """Build regions and their stats from a label image (0 = background).

        Only valid pixels count; labels are kept as given (not renumbered). ``area_m2`` is the
        projected pixel area corrected by the region's mean-normal tilt; ``bbox`` is (N, 4)
        int32 ``[u0, v0, u1, v1]`` inclusive over the region's pixels. One sort of the pixels
        by label (a radix sort when labels fit 16 bits) serves the bounding boxes, ``pixels()``
        and the sums (per-region float64 sums of the gathered pixels, in memory order).
        """
        lab = _checked_labels(labels, capture)
        order, starts, ends, ids = _sort_by_label(lab.ravel())
        return cls._from_sorted(lab, capture, order, starts, ends, ids, None, debug)

    @classmethod
    def from_components(cls, components: np.ndarray, capture: Capture, min_area_m2: float,
                        debug: Mapping[str, np.ndarray] | None = None) -> Regions:
        """:meth:`from_labels` of a component image whose pieces smaller than ``min_area_m2``
        (their pixels' projected area, not tilt-corrected) are dropped, the others numbered
        1..N in the order of their component numbers. The one pixel sort serves both the area
        test and the stats, so this costs no more than :meth:`from_labels` alone."""
        lab = _checked_labels(components, capture)
        order, starts, ends, ids = _sort_by_label(lab.ravel())
        count = (ends - starts).astype(np.int64)
        projected = _segment_sums(capture.pixel_area_m2.reshape(-1), order, starts)
        keep = projected >= min_area_m2
        if not keep.all():
            order = order[np.repeat(keep, count)]
            count, projected = count[keep], projected[keep]
            ends = np.cumsum(count).astype(np.int64)
            starts = ends - count
        numbered = np.arange(1, int(keep.sum()) + 1, dtype=np.int32)
        if not keep.all() or not np.array_equal(ids, numbered):
            lut = np.zeros(int(ids.max(initial=0)) + 1, np.int32)
            lut[ids[keep]] = numbered
            lab = np.take(lut, lab)
        return cls._from_sorted(lab, capture, order, starts, ends, numbered, projected, debug)

    @classmethod
    def _from_sorted(cls, lab: np.ndarray, capture: Capture, order: np.ndarray, starts: np.ndarray,
                     ends: np.ndarray, ids: np.ndarray, projected: np.ndarray | None,
                     debug: Mapping[str, np.ndarray] | None) -> Regions:
        """Regions of ``lab`` from its label-sorted pixels (:func:`_sort_by_label`); ``projected``
        is their summed pixel area if already known."""
        count = (ends - starts).astype(np.int64)
        if ids.size:
            cen, normal, area = _region_stats(capture, order, starts, count, projected)
        else:
            cen = normal = np.zeros((0, 3))
            area = np.zeros(0)
        return cls._assemble(lab, ids, count, area, cen, normal, order, starts, ends, debug)

    def relabelled(self, labels: np.ndarray, capture: Capture, changed: np.ndarray) -> Regions:
        """Regions of a label image that differs from this one only inside the regions
        ``changed`` (ids; e.g. product tops cut to their circle or merged): the other regions'
        stats are reused, the changed ones recomputed from their own pixels. Only the pixels of
        regions whose pixels differ are sorted again (:func:`_resort_by_label`)."""
        lab = _checked_labels(labels, capture)
        order, starts, ends, ids, kept = _resort_by_label(self, lab.ravel())
        count = (ends - starts).astype(np.int64)
        changed = np.asarray(changed, dtype=np.int64)
        old_pos = np.searchsorted(self.ids, ids)
        old_pos = np.minimum(old_pos, max(len(self.ids) - 1, 0))
        reused = (self.ids[old_pos] == ids) & ~np.isin(ids, changed) if len(self.ids) else np.zeros(len(ids), bool)
        cen = np.zeros((len(ids), 3))
        normal = np.zeros((len(ids), 3))
        area = np.zeros(len(ids))
        cen[reused], normal[reused], area[reused] = (self.centroid[old_pos[reused]], self.normal[old_pos[reused]],
                                                      self.area_m2[old_pos[reused]])
        redo = np.nonzero(~reused)[0]
        if redo.size:
            idx = np.concatenate([order[starts[i]:ends[i]] for i in redo])
            seg_starts = np.concatenate([[0], np.cumsum(count[redo])[:-1]]).astype(np.int64)
            cen[redo], normal[redo], area[redo] = _region_stats(capture, idx, seg_starts, count[redo])
        bbox = None
        if ids.size:  # a region with the same pixels keeps its box
            bbox = np.empty((len(ids), 4), np.int32)
            bbox[kept >= 0] = self.bbox[kept[kept >= 0]]
            moved = np.flatnonzero(kept < 0)
            if moved.size:
                sub = np.concatenate([order[starts[i]:ends[i]] for i in moved])
                sub_ends = np.cumsum(count[moved])
                bbox[moved] = _bboxes(sub, sub_ends - count[moved], sub_ends, lab.shape)
        return type(self)._assemble(lab, ids, count, area, cen, normal, order, starts, ends, self.debug, bbox)

    @classmethod
    def _assemble(cls, lab: np.ndarray, ids: np.ndarray, count: np.ndarray, area: np.ndarray, cen: np.ndarray,
                  normal: np.ndarray, order: np.ndarray, starts: np.ndarray, ends: np.ndarray,
                  debug: Mapping[str, np.ndarray] | None, bbox: np.ndarray | None = None) -> Regions:
        if bbox is None:
            bbox = _bboxes(order, starts, ends, lab.shape) if ids.size else np.zeros((0, 4))
        regions = cls(labels=lab, ids=ids, pixel_count=count, area_m2=np.asarray(area, dtype=np.float64),
                      centroid=np.asarray(cen, dtype=np.float64), normal=np.asarray(normal, dtype=np.float64),
                      bbox=bbox.astype(np.int32), debug=dict(debug or {}))
        regions.__dict__["_pixel_order"] = (order, starts, ends)
        return regions

    def with_stats(self, **stats: np.ndarray) -> Regions:
        """A copy with some per-region stats replaced (e.g. ``centroid``); the labels and ids
        are the same, so the pixel sort and id index carry over instead of being recomputed."""
        unknown = set(stats) - {"pixel_count", "area_m2", "centroid", "normal", "bbox"}
        if unknown:
            raise ValueError(f"with_stats: not a per-region stat: {sorted(unknown)}")
        out = replace(self, **stats)
        for key in ("_pixel_order", "index_of"):
            if key in self.__dict__:
                out.__dict__[key] = self.__dict__[key]
        return out

    def __len__(self) -> int:
        return int(self.ids.size)

    @cached_property
    def _pixel_order(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        # set by from_labels; computed here only for Regions built directly
        flat = self.labels.ravel()
        order = np.argsort(flat, kind="stable")
        sorted_ids = flat[order]
        starts = np.searchsorted(sorted_ids, self.ids, side="left")
        ends = np.searchsorted(sorted_ids, self.ids, side="right")
        return order, starts, ends

    @cached_property
    def index_of(self) -> dict[int, int]:
        """Position of each region id in the stat arrays."""
        return {int(r): i for i, r in enumerate(self.ids)}

    def pixels(self, region_id: int) -> np.ndarray:
        """Flat (row-major) pixel indices of one region, without scanning the image."""
        order, starts, ends = self._pixel_order
        i = self.index_of[int(region_id)]
        return order[starts[i]:ends[i]]

    def pixels_of(self, region_ids: tuple[int, ...] | list[int] | np.ndarray) -> np.ndarray:
        """Flat pixel indices of several regions, concatenated."""
        parts = [self.pixels(r) for r in region_ids]
        return np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)


def _checked_labels(labels: np.ndarray, capture: Capture) -> np.ndarray:
    labels = np.asarray(labels)
    if labels.shape != capture.valid.shape:
        raise ValueError(f"label image has shape {labels.shape}, capture is {capture.valid.shape}")
    if labels.dtype == np.int32 and labels.ndim == 2 and labels.size and labels.flags.c_contiguous:
        lab = cv2.copyTo(labels, np.ascontiguousarray(capture.valid).view(np.uint8))  # new, 0 where invalid
    else:
        lab = np.where(capture.valid, labels, 0).astype(np.int32, copy=False)
    if lab.size and lab.min() < 0:
        raise ValueError("labels must be >= 0 (0 = no region)")
    return lab


def _sort_by_label(flat: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Pixel indices sorted by label (background dropped), segment starts/ends and the ids.

    What a stable argsort of the labels gives, so each label's pixels stay in memory order, but
    sorting the runs of equal labels (far fewer than pixels; a radix sort when labels fit 16
    bits) and expanding them again; the segment bounds come from the run lengths per label.
    """
    if not flat.size:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int32)
    change = np.flatnonzero(flat[1:] != flat[:-1])
    run_start = np.empty(change.size + 1, np.int64)
    run_start[0] = 0
    run_start[1:] = change + 1
    run_len = np.diff(run_start, append=flat.size)
    run_lab = flat[run_start]
    fg = run_lab != 0
    run_start, run_len, run_lab = run_start[fg], run_len[fg], run_lab[fg]
    top = int(run_lab.max(initial=0))
    by = np.argsort(run_lab.astype(np.uint16) if top < 65536 else run_lab, kind="stable")
    run_start, run_len, run_lab = run_start[by], run_len[by], run_lab[by]
    run_end = np.cumsum(run_len)
    order = np.ones(int(run_end[-1]) if run_end.size else 0, np.int64)  # steps between pixels
    if order.size:
        order[0] = run_start[0]
        order[run_end[:-1]] = run_start[1:] - (run_start[:-1] + run_len[:-1] - 1)
        np.cumsum(order, out=order)
    counts = np.bincount(run_lab, weights=run_len, minlength=top + 1).astype(np.int64)
    ids = np.flatnonzero(counts[1:]).astype(np.int32) + np.int32(1)
    ends = np.cumsum(counts[ids]).astype(np.int64)
    starts = ends - counts[ids]
    return order, starts, ends, ids


def _resort_by_label(old: Regions, flat: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                                                 np.ndarray]:
    """:func:`_sort_by_label` of ``flat`` (the (H*W,) labels of an image that differs from
    ``old.labels`` in few pixels), plus ``kept``: (N,) int64 position in ``old`` of each region
    whose pixels are all unchanged, -1 for the others.

    Only the pixels of labels that some differing pixel had or has are sorted again; the
    other regions' pixel runs are copied from ``old`` (the same runs a full sort gives). When
    ``old``'s ids are not exactly its labels (a ``Regions`` built by hand), all are sorted again.
    """
    old_flat = old.labels.ravel()
    order0, starts0, ends0 = old._pixel_order
    n_old = len(old.ids)
    count0 = ends0 - starts0
    if int(count0.sum()) != int(np.count_nonzero(old_flat)) or not bool((count0 > 0).all()) or \
            (n_old > 1 and not bool((np.diff(old.ids) > 0).all())):
        order, starts, ends, ids = _sort_by_label(flat)
        return order, starts, ends, ids, np.full(len(ids), -1, np.int64)
    diff = np.flatnonzero(flat != old_flat)
    top = max(int(old.ids.max(initial=0)), int(flat[diff].max(initial=0))) + 1
    touched = np.bincount(old_flat[diff], minlength=top) + np.bincount(flat[diff], minlength=top) > 0
    keep = ~touched[old.ids]  # regions none of whose pixels changed or was added to
    # every pixel a touched label has now either changed or had that label before
    redo = np.zeros(flat.size, bool)
    redo[diff] = True
    for i in np.flatnonzero(~keep):
        redo[order0[starts0[i]:ends0[i]]] = True
    redo = np.flatnonzero(redo)
    sub, sub_starts, new_ends, new_ids = _sort_by_label(flat[redo])
    redo, new_count = redo[sub], new_ends - sub_starts
    kept_pos = np.flatnonzero(keep)
    ids = np.concatenate([old.ids[kept_pos], new_ids]).astype(np.int32)  # disjoint: new ids are touched
    by_id = np.argsort(ids, kind="stable")
    ids = ids[by_id]
    count = np.concatenate([count0[kept_pos], new_count]).astype(np.int64)[by_id]
    runs = [(order0, int(starts0[i]), int(ends0[i])) for i in kept_pos] + \
           [(redo, int(e - c), int(e)) for e, c in zip(new_ends, new_count, strict=True)]
    parts = [runs[j] for j in by_id]
    order = np.concatenate([a[lo:hi] for a, lo, hi in parts]) if parts else np.zeros(0, np.int64)
    ends = np.cumsum(count).astype(np.int64)
    kept = np.concatenate([kept_pos, np.full(len(new_ids), -1)]).astype(np.int64)[by_id]
    return order, ends - count, ends, ids, kept


@lru_cache(maxsize=4)
def _column_of_pixel(h: int, w: int) -> np.ndarray:
    """(h * w,) int32 read-only column of every flat pixel index of an image ``w`` wide: a
    gather from it is 2.5x faster than ``flat % w`` on a million pixels."""
    cols = np.tile(np.arange(w, dtype=np.int32), h)
    cols.setflags(write=False)
    return cols


def _bboxes(order: np.ndarray, starts: np.ndarray, ends: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(N, 4) ``[u0, v0, u1, v1]`` inclusive of the label-sorted pixel runs ``order[starts:ends]``
    (flat indices of an image of ``shape`` (H, W), each run in memory order: its first and last rows are
    at its ends)."""
    h, w = (int(x) for x in shape)
    uu = np.take(_column_of_pixel(h, w), order, mode="clip")  # (in range: no bounds check)
    return np.stack([np.minimum.reduceat(uu, starts), order[starts] // w,
                     np.maximum.reduceat(uu, starts), order[ends - 1] // w], 1)


_BACKGROUND_MIN_PIXELS = 200_000
"""Region stats over more pixels than this sum the normals on the helper thread."""


def _segment_sums(values: np.ndarray, idx: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """float64 sums of ``values`` (first axis: flat pixels) gathered at ``idx`` (flat pixel
    indices, so in range: gathered without a bounds check), per segment."""
    return np.add.reduceat(np.take(values, idx, axis=0, mode="clip"), starts, axis=0, dtype=np.float64)


def _region_stats(capture: Capture, idx: np.ndarray, starts: np.ndarray, count: np.ndarray,
                  projected: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centroid, mean normal and tilt-corrected metric area per region.

    ``idx`` holds flat pixel indices grouped by region (each region's pixels in memory order),
    region ``i`` being ``idx[starts[i]:starts[i] + count[i]]``. Values are gathered once per
    per-pixel map and summed per segment in float64; ``projected`` is the regions' summed pixel
    area if already known.
    """
    def sums(values: np.ndarray) -> np.ndarray:
        return _segment_sums(values, idx, starts)

    def plane_sums(planes: tuple[np.ndarray, ...], zero_nan: bool = False) -> np.ndarray:
        # one coordinate plane at a time: a 1-D gather is faster than one of (N, 3) rows, and
        # each column is summed in the same order
        columns = []
        for plane in planes:
            values = np.take(plane.reshape(-1), idx, mode="clip")  # (in range; 25% faster unchecked)
            if zero_nan:
                np.copyto(values, np.float32(0), where=np.isnan(values))
            columns.append(np.add.reduceat(values, starts, dtype=np.float64))
        return np.stack(columns, axis=1)

    normal_planes = capture.normal_planes

    def normal_sums() -> np.ndarray:
        return plane_sums(normal_planes, zero_nan=True)

    pending = background(normal_sums) if idx.size > _BACKGROUND_MIN_PIXELS else None
    cen = plane_sums(capture.filled_planes) / count[:, None]  # (region pixels are valid: the planes hold them)
    nsum = pending.result() if pending is not None else normal_sums()
    with np.errstate(invalid="ignore", divide="ignore"):
        normal = nsum / np.linalg.norm(nsum, axis=1, keepdims=True)
    if projected is None:
        projected = sums(capture.pixel_area_m2.reshape(-1))
    area = projected * geometry.tilt_factor(normal, cen)
    return cen, normal, area


@dataclass(frozen=True, eq=False)
class Classification:
    """A label per region (aligned with ``regions.ids``) and the regions they refer to.

    A classifier may refine the regions (e.g. keep only the part of a product top that
    overlaps its circle), so it returns the regions the labels describe. ``details`` holds
    optional per-region arrays for inspection (e.g. ``circle``: (N, 3) u, v, r_px).
    """

    regions: Regions
    labels: tuple[str, ...]
    details: Mapping[str, np.ndarray] = field(default_factory=dict)

    def ids_with(self, label: str) -> np.ndarray:
        """Region ids carrying ``label``."""
        mask = np.fromiter((lab == label for lab in self.labels), dtype=bool, count=len(self.labels))
        return self.regions.ids[mask]


@dataclass(frozen=True)
class Group:
    """Regions that together make one item. ``info`` carries grouper facts the pose
    estimator may use (e.g. ``spacing_m``: the product centre spacing of a pack)."""

    region_ids: tuple[int, ...]
    info: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class Grouping:
    """A grouper's output: the groups, plus optional inspection data (e.g. the surface graph
    as ``nodes`` (N, 3), ``edges_kept`` / ``edges_cut`` (E, 2) region-id pairs, ``median_m``)."""

    groups: tuple[Group, ...]
    debug: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Item:
    """One pickable item: its pose (``camera_from_item``, origin at the top-face centre, +z the
    top face's outward normal, +x along its longer side) and top-face size [x, y] (+ height)."""

    kind: str
    pose: np.ndarray
    size: tuple[float, ...]
    score: float
    region_ids: tuple[int, ...] = ()
    label: str = ""
    stages: Mapping[str, str] = field(default_factory=dict)
    reasons: tuple[str, ...] = ()

    @property
    def center(self) -> np.ndarray:
        """(3,) top-face centre in the camera frame."""
        return np.asarray(self.pose)[:3, 3]

    def top_corners(self) -> np.ndarray:
        """(4, 3) camera-frame corners of the top-face rectangle."""
        return top_face_corners(np.asarray(self.pose), self.size[0], self.size[1])


def top_face_corners(pose: np.ndarray, size_x: float, size_y: float) -> np.ndarray:
    """(4, 3) camera-frame corners of a top-face rectangle of ``size_x`` by ``size_y`` metres
    centred at the origin of ``pose`` (4x4 camera_from_item) in its x-y plane."""
    hx, hy = size_x / 2.0, size_y / 2.0
    local = np.array([[-hx, -hy, 0, 1], [hx, -hy, 0, 1], [hx, hy, 0, 1], [-hx, hy, 0, 1]])
    return (np.asarray(pose, dtype=np.float64) @ local.T).T[:, :3]


@dataclass(frozen=True)
class PoseFailure:
    """An expected failure of a pose estimator (too few points, poor fit). False-valued."""

    reason: str
    region_ids: tuple[int, ...] = ()
    label: str = ""
    stages: Mapping[str, str] = field(default_factory=dict)

    def __bool__(self) -> bool:
        return False


@dataclass(frozen=True)
class Result:
    """Everything one capture produced: items in pick order, failures with reasons, timing."""

    items: tuple[Item, ...]
    failures: tuple[PoseFailure, ...] = ()
    timing_ms: Mapping[str, float] = field(default_factory=dict)
    scene: str = "capture"


@dataclass(frozen=True)
class GroundTruthItem:
    """One ground-truth item (FORMATS.md section 2): ``size`` = [x, y, height], x >= y."""

    id: str
    category: str
    kind: str
    pose: np.ndarray
    size: tuple[float, float, float]
    occluded: bool = False

    def top_corners(self) -> np.ndarray:
        """(4, 3) camera-frame corners of the top-face rectangle."""
        return top_face_corners(self.pose, self.size[0], self.size[1])


@dataclass(frozen=True, eq=False)
class SyntheticScene:
    """A generated capture with its exact ground truth (from a ``scene_source`` plugin).

    ``layout`` is the source's own description of the scene and ``layout_text`` the same as
    text that the source can read back to render the scene again; ``debug`` holds noise-free
    per-pixel maps of the rendering (e.g. ``item``: (H, W) int32, 0 = none, i + 1 = ground-truth
    item i; ``part``: (H, W) uint8 face tag).
    """

    capture: Capture
    ground_truth: tuple[GroundTruthItem, ...]
    sensor: str
    layout: Any = None
    layout_text: str = ""
    debug: Mapping[str, np.ndarray] = field(default_factory=dict)
