"""Per-scene scoring: recognition, pose and size errors of recognised items, false positives,
merges, splits and latency.

Poses are 4x4 ``camera_from_item`` (metres); errors are reported in millimetres and degrees.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from framework.evaluation.matching import false_positive_mask, greedy_match
from framework.evaluation.params import EvalParams
from framework.evaluation.rectangles import coverage_matrix, iou_matrix, project_rectangles
from framework.types import Camera, GroundTruthItem, Item, Result

ERROR_FIELDS: tuple[str, ...] = ("translation_mm", "normal_deg", "inplane_deg", "size_x_mm", "size_y_mm")
"""Per-item error arrays of a :class:`SceneScore`, in report order."""


@dataclass(frozen=True, eq=False)
class SceneScore:
    """How one config did on one scene with G ground-truth items and D detections.

    Per-item arrays are (G,) and aligned with ``gt_ids``; errors are NaN for items that were not
    recognised. ``error`` is set (and every scored item unrecognised) when the run failed.
    """

    scene: str
    gt_ids: tuple[str, ...]
    categories: tuple[str, ...]
    scored: np.ndarray
    recognised: np.ndarray
    matched_det: np.ndarray
    iou: np.ndarray
    translation_mm: np.ndarray
    normal_deg: np.ndarray
    inplane_deg: np.ndarray
    size_x_mm: np.ndarray
    size_y_mm: np.ndarray
    n_detections: int
    false_positives: int
    merges: int
    splits: int
    latency_ms: float | None
    error: str | None = None
    occluded_partial: int = 0
    """Detections paired with an occluded item below the IoU threshold (its visible strip): not
    false positives (FORMATS.md section 2), counted so the stricter reading can be reported."""
    refusals: tuple[str, ...] = ()
    """The kind (:func:`refusal_kind`) of each of the result's failures: items the pipeline found
    but did not offer (merged packs, covered faces, duplicates, faces cut by the image border)."""

    @property
    def failed(self) -> bool:
        return self.error is not None

    @property
    def n_scored(self) -> int:
        return int(self.scored.sum())

    @property
    def n_recognised(self) -> int:
        return int(self.recognised.sum())


def _poses_sizes(items: Sequence[GroundTruthItem] | Sequence[Item]) -> tuple[np.ndarray, np.ndarray]:
    if not items:
        return np.zeros((0, 4, 4)), np.zeros((0, 2))
    poses = np.stack([np.asarray(it.pose, dtype=np.float64) for it in items])
    sizes = np.array([[float(it.size[0]), float(it.size[1])] for it in items])
    return poses, sizes


def normal_error_deg(gt_poses: np.ndarray, det_poses: np.ndarray) -> np.ndarray:
    """Angle between top-face normals (item +z axes).

    Parameters
    ----------
    gt_poses, det_poses : (N, 4, 4) camera_from_item, paired row by row.

    Returns
    -------
    (N,) degrees in [0, 180].
    """
    dot = np.einsum("ni,ni->n", gt_poses[:, :3, 2], det_poses[:, :3, 2])
    return np.degrees(np.arccos(np.clip(dot, -1.0, 1.0)))


def inplane_error_deg(gt_poses: np.ndarray, gt_sizes: np.ndarray, det_poses: np.ndarray,
                      det_sizes: np.ndarray, square_rel_tol: float) -> np.ndarray:
    """In-plane rotation error of the long axis, symmetric under 180 deg about z.

    The detection's long axis (its x axis, or its y axis when it reports y > x) is projected
    into the ground truth's top plane and its angle to the ground truth's x axis taken, folded
    into [0, 90]. For a square ground-truth face (y >= (1 - ``square_rel_tol``) x) the x axis is
    only defined up to 90 deg, so the angle is folded into [0, 45].

    Parameters
    ----------
    gt_poses, det_poses : (N, 4, 4) camera_from_item.
    gt_sizes, det_sizes : (N, 2) metres, x and y extents.
    square_rel_tol : relative x-y difference under which a face counts as square.

    Returns
    -------
    (N,) degrees.
    """
    det_long = np.where((det_sizes[:, 0] >= det_sizes[:, 1])[:, None], det_poses[:, :3, 0], det_poses[:, :3, 1])
    c = np.einsum("ni,ni->n", det_long, gt_poses[:, :3, 0])
    s = np.einsum("ni,ni->n", det_long, gt_poses[:, :3, 1])
    ang = np.mod(np.degrees(np.arctan2(s, c)), 180.0)
    err = np.minimum(ang, 180.0 - ang)
    square = gt_sizes[:, 1] >= (1.0 - square_rel_tol) * gt_sizes[:, 0]
    err90 = np.mod(err, 90.0)
    return np.where(square, np.minimum(err90, 90.0 - err90), err)


def size_errors_mm(gt_sizes: np.ndarray, det_sizes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Absolute errors of the x and y extents, each pair sorted so x >= y.

    Parameters
    ----------
    gt_sizes, det_sizes : (N, 2) metres.

    Returns
    -------
    Two (N,) arrays of millimetres: the long-side and the short-side error.
    """
    g = -np.sort(-gt_sizes, axis=1)
    d = -np.sort(-det_sizes, axis=1)
    err = np.abs(g - d) * 1000.0
    return err[:, 0], err[:, 1]


def _distinct_pairs(rects: np.ndarray, max_iou: float) -> np.ndarray:
    """(N, N) bool: pairs of different rectangles overlapping with IoU below ``max_iou``."""
    return (iou_matrix(rects, rects) < max_iou) & ~np.eye(len(rects), dtype=bool)


def _holds_two(inside: np.ndarray, distinct: np.ndarray) -> np.ndarray:
    """(A,) bool: rows of ``inside`` (A, B) holding at least one ``distinct`` (B, B) pair."""
    held = inside.astype(np.int64)
    return ((held @ distinct.astype(np.int64)) * held).sum(axis=1) > 0


def count_merges_splits(gt_rects: np.ndarray, det_rects: np.ndarray, cover_fraction: float,
                        distinct_iou: float) -> tuple[int, int]:
    """Count merges and splits between ground-truth and detection rectangles.

    A merge is a detection holding >= ``cover_fraction`` of the area of each of two ground-truth
    rectangles; a split is a ground-truth rectangle holding >= ``cover_fraction`` of each of two
    detections. The two held rectangles must be distinct (IoU with each other below
    ``distinct_iou``), so two duplicate detections of one item are false positives, not a split.
    Pass only the scored (non-occluded) ground truth: an occluded item seen in pieces, or under
    an item on top of it, is not held against the method.

    Parameters
    ----------
    gt_rects : (G, 4) pixel rectangles.
    det_rects : (D, 4) pixel rectangles.
    cover_fraction : in (0, 1].
    distinct_iou : in (0, 1].

    Returns
    -------
    (merges, splits).
    """
    if len(gt_rects) == 0 or len(det_rects) == 0:
        return 0, 0
    gt_in_det = coverage_matrix(gt_rects, det_rects) >= cover_fraction  # (G, D)
    det_in_gt = coverage_matrix(det_rects, gt_rects) >= cover_fraction  # (D, G)
    merges = int(_holds_two(gt_in_det.T, _distinct_pairs(gt_rects, distinct_iou)).sum())
    splits = int(_holds_two(det_in_gt.T, _distinct_pairs(det_rects, distinct_iou)).sum())
    return merges, splits


def _nan(n: int) -> np.ndarray:
    return np.full(n, np.nan)


def score_scene(gt: Sequence[GroundTruthItem], result: Result, camera: Camera,
                params: EvalParams | None = None, scene: str | None = None) -> SceneScore:
    """Score one result against its ground truth (FORMATS.md section 4).

    Occluded ground-truth items take part in matching (so a detection of one is not a false
    positive) but are not scored, nor counted in merges and splits. Errors are computed for
    recognised items only: translation of the top-face centre, angle of the top-face normal,
    in-plane angle of the long axis, and the sorted x / y extents.
    """
    params = params or EvalParams()
    gt = list(gt)
    dets = list(result.items)
    g = len(gt)
    gt_poses, gt_sizes = _poses_sizes(gt)
    det_poses, det_sizes = _poses_sizes(dets)
    gt_rects = project_rectangles(gt_poses, gt_sizes, camera)
    det_rects = project_rectangles(det_poses, det_sizes, camera)
    iou = iou_matrix(gt_rects, det_rects)
    matching = greedy_match(iou)
    occluded = np.array([it.occluded for it in gt], dtype=bool)
    scored = ~occluded
    recognised = scored & (matching.gt_to_det >= 0) & (matching.iou >= params.min_iou)
    fp = false_positive_mask(iou, matching, occluded, params.min_iou)
    strict_fp = false_positive_mask(iou, matching, occluded, params.min_iou, excuse_occluded_matches=False)
    merges, splits = count_merges_splits(gt_rects[scored], det_rects, params.cover_fraction, params.min_iou)

    errors = {name: _nan(g) for name in ERROR_FIELDS}
    idx = np.nonzero(recognised)[0]
    if idx.size:
        di = matching.gt_to_det[idx]
        gp, dp = gt_poses[idx], det_poses[di]
        gs, ds = gt_sizes[idx], det_sizes[di]
        errors["translation_mm"][idx] = np.linalg.norm(gp[:, :3, 3] - dp[:, :3, 3], axis=1) * 1000.0
        errors["normal_deg"][idx] = normal_error_deg(gp, dp)
        errors["inplane_deg"][idx] = inplane_error_deg(gp, gs, dp, ds, params.square_rel_tol)
        sx, sy = size_errors_mm(gs, ds)
        errors["size_x_mm"][idx] = sx
        errors["size_y_mm"][idx] = sy
    total = result.timing_ms.get("total")
    return SceneScore(
        scene=scene if scene is not None else result.scene,
        gt_ids=tuple(it.id for it in gt), categories=tuple(it.category for it in gt),
        scored=scored, recognised=recognised, matched_det=matching.gt_to_det, iou=matching.iou,
        n_detections=len(dets), false_positives=int(fp.sum()), merges=merges, splits=splits,
        latency_ms=float(total) if total is not None else None,
        occluded_partial=int(strict_fp.sum() - fp.sum()),
        refusals=tuple(refusal_kind(f.reason) for f in result.failures), **errors)


_KIND_END = re.compile(r"[:?(]")
_NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?")


def refusal_kind(reason: str) -> str:
    """A failure reason's kind: its text up to the first colon, question mark (kept) or bracket,
    numbers replaced by ``#``, at most 48 characters ("merged packs? a 1.2 x 0.3 m pack ..." ->
    "merged packs?", "covered: 80% ..." -> "covered", "only 12 of 40 points support the best
    cylinder" -> "only # of # points support the best cylinder")."""
    m = _KIND_END.search(reason)
    kind = reason if m is None else reason[:m.start() + (1 if m.group() == "?" else 0)]
    return _NUMBER.sub("#", kind).strip()[:48].rstrip() or "(no reason)"


def failed_scene_score(scene: str, gt: Sequence[GroundTruthItem], error: str) -> SceneScore:
    """The score of a scene whose run failed: every scored item unrecognised, no detections."""
    gt = list(gt)
    g = len(gt)
    scored = np.array([not it.occluded for it in gt], dtype=bool)
    return SceneScore(
        scene=scene, gt_ids=tuple(it.id for it in gt), categories=tuple(it.category for it in gt),
        scored=scored, recognised=np.zeros(g, dtype=bool), matched_det=np.full(g, -1, dtype=np.int64),
        iou=np.zeros(g), n_detections=0, false_positives=0, merges=0, splits=0, latency_ms=None,
        error=error, **{name: _nan(g) for name in ERROR_FIELDS})
