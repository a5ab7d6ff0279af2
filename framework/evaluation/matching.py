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


def false_positive_mask(iou: np.ndarray, matching: Matching, occluded: np.ndarray, min_iou: float,
                        excuse_occluded_matches: bool = True) -> np.ndarray:
    """(D,) bool: detections that are false positives.

    A detection is not a false positive when it is matched with IoU >= ``min_iou`` to a scored
    ground-truth item; when the one-to-one matching pairs it with an occluded item, at any overlap
    (FORMATS.md section 2: "a detection matched to them is not a false positive either"; the
    visible strip of a covered item has a small IoU with its whole top face); or when it overlaps
    an occluded item with IoU >= ``min_iou`` (a second detection of a covered item). A detection
    paired with a scored item below ``min_iou`` (a merge, a piece of an item) is a false positive.

    Parameters
    ----------
    iou : (G, D) float.
    matching : the greedy matching of ``iou``.
    occluded : (G,) bool.
    min_iou : the recognition threshold.
    excuse_occluded_matches : False gives the stricter reading, where a detection paired with an
        occluded item below ``min_iou`` is a false positive too.
    """
    iou = np.asarray(iou, dtype=np.float64)
    d = iou.shape[1]
    occ = np.asarray(occluded, dtype=bool)
    matched = matching.det_to_gt >= 0
    good_match = np.zeros(d, dtype=bool)
    good_match[matched] = iou[matching.det_to_gt[matched], np.nonzero(matched)[0]] >= min_iou
    on_occluded = occluded_matches(matching, occ) if excuse_occluded_matches else np.zeros(d, dtype=bool)
    if occ.any():
        on_occluded |= (iou[occ] >= min_iou).any(axis=0)
    return ~(good_match | on_occluded)


def occluded_matches(matching: Matching, occluded: np.ndarray) -> np.ndarray:
    """(D,) bool: detections the one-to-one matching pairs with an occluded ground-truth item."""
    out = np.zeros(matching.det_to_gt.shape[0], dtype=bool)
    matched = matching.det_to_gt >= 0
    out[matched] = np.asarray(occluded, dtype=bool)[matching.det_to_gt[matched]]
    return out
