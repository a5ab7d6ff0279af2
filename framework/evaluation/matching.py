"""One-to-one greedy matching of ground truth to detections by highest IoU (FORMATS.md
section 4), and the false positives it leaves."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class Matching:
    """The outcome of :func:`greedy_match` for G ground-truth items and D detections.

    ``gt_to_det`` (G,) int: the matched detection or -1; ``det_to_gt`` (D,) int likewise;
    ``iou`` (G,) float: the IoU of each ground-truth item's match (0 when unmatched).
    """

    gt_to_det: np.ndarray
    det_to_gt: np.ndarray
    iou: np.ndarray


def greedy_match(iou: np.ndarray) -> Matching:
    """Match greedily: take the pair with the highest IoU, drop its row and column, repeat.

    Only pairs with IoU > 0 are matched. Ties are broken by ground-truth index, then detection
    index, so the result is deterministic. Because pairs are taken in descending IoU, the pairs
    at or above any threshold are exactly those greedy matching above that threshold would give.

    Parameters
    ----------
    iou : (G, D) float, rows ground truth, columns detections.
    """
    iou = np.asarray(iou, dtype=np.float64)
    g, d = iou.shape
    gt_to_det = np.full(g, -1, dtype=np.int64)
    det_to_gt = np.full(d, -1, dtype=np.int64)
    match_iou = np.zeros(g)
    rows, cols = np.nonzero(iou > 0)
    if rows.size:
        order = np.lexsort((cols, rows, -iou[rows, cols]))
        for r, c in zip(rows[order].tolist(), cols[order].tolist(), strict=True):
            if gt_to_det[r] < 0 and det_to_gt[c] < 0:
                gt_to_det[r] = c
                det_to_gt[c] = r
                match_iou[r] = iou[r, c]
    return Matching(gt_to_det=gt_to_det, det_to_gt=det_to_gt, iou=match_iou)


def false_positive_mask(iou: np.ndarray, matching: Matching, occluded: np.ndarray, min_iou: float) -> np.ndarray:
    """(D,) bool: detections that are false positives.

    A detection is not a false positive when it is matched with IoU >= ``min_iou`` to any
    ground-truth item (occluded or not), or when it overlaps an occluded ground-truth item with
    IoU >= ``min_iou`` (occluded items are not scored, so nothing seen of them is held against
    the method).

    Parameters
    ----------
    iou : (G, D) float.
    matching : the greedy matching of ``iou``.
    occluded : (G,) bool.
    min_iou : the recognition threshold.
    """
    iou = np.asarray(iou, dtype=np.float64)
    d = iou.shape[1]
    good_match = np.zeros(d, dtype=bool)
    matched = matching.det_to_gt >= 0
    good_match[matched] = iou[matching.det_to_gt[matched], np.nonzero(matched)[0]] >= min_iou
    occ = np.asarray(occluded, dtype=bool)
    on_occluded = (iou[occ] >= min_iou).any(axis=0) if occ.any() else np.zeros(d, dtype=bool)
    return ~(good_match | on_occluded)
