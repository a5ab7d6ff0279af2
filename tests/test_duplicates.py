"""Items claiming one top face: the contained or worse-fitting duplicate is dropped, items
stacked above each other or merely touching are kept."""

from __future__ import annotations

import math

import numpy as np
import pytest

from framework.duplicates import find_duplicates, shared_fraction
from framework.geometry import convex_overlap_area
from framework.types import Item


def _item(x: float, y: float, z: float, sx: float, sy: float, yaw_deg: float = 0.0, score: float = 0.9,
          tilt_deg: float = 0.0) -> Item:
    """A top face centred at (x, y, z) in the camera frame, facing the camera (+z item = -z camera),
    turned by ``yaw_deg`` in its plane and tilted about the camera x axis by ``tilt_deg``."""
    a, t = math.radians(yaw_deg), math.radians(tilt_deg)
    face_up = np.array([[1, 0, 0], [0, -1, 0], [0, 0, -1]], dtype=float)  # item z towards the camera
    yaw = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    tilt = np.array([[1, 0, 0], [0, math.cos(t), -math.sin(t)], [0, math.sin(t), math.cos(t)]])
    pose = np.eye(4)
    pose[:3, :3] = tilt @ face_up @ yaw
    pose[:3, 3] = (x, y, z)
    return Item(kind="box", pose=pose, size=(sx, sy), score=score)


def test_shared_fraction_of_a_square_turned_45_degrees_inside_its_twin():
    outer = _item(0.0, 0.0, 2.5, 0.2, 0.2)
    inner = _item(0.0, 0.0, 2.5, 0.2, 0.2, yaw_deg=45.0)
    assert shared_fraction(inner, outer) == pytest.approx(2 * math.sqrt(2) - 2, abs=1e-4)
    assert shared_fraction(_item(0.1, 0.0, 2.5, 0.1, 0.2), outer) == pytest.approx(0.5, abs=1e-4)
    assert shared_fraction(_item(1.0, 0.0, 2.5, 0.1, 0.1), outer) == 0.0


def test_small_face_inside_a_large_one_at_the_same_height_is_dropped():
    items = [_item(0.3, 0.1, 2.6, 0.12, 0.1), _item(0.3, 0.1, 2.605, 0.5, 0.3), _item(-0.4, 0.0, 2.6, 0.3, 0.2)]
    dropped = find_duplicates(items, min_shared=0.8, same_level_m=0.02)
    assert list(dropped) == [0]
    assert dropped[0][0] == 1 and dropped[0][1] == pytest.approx(1.0)


def test_stacked_and_touching_items_are_kept():
    stacked = [_item(0.0, 0.0, 2.4, 0.2, 0.15), _item(0.0, 0.0, 2.7, 0.6, 0.4)]  # a box on a larger box
    touching = [_item(0.0, 0.0, 2.6, 0.4, 0.3), _item(0.4, 0.0, 2.6, 0.4, 0.3)]
    half_over = [_item(0.0, 0.0, 2.6, 0.4, 0.3), _item(0.2, 0.0, 2.6, 0.4, 0.3)]
    for items in (stacked, touching, half_over):
        assert find_duplicates(items, min_shared=0.8, same_level_m=0.02) == {}


def test_the_same_face_found_twice_keeps_the_better_fit():
    items = [_item(0.0, 0.0, 2.6, 0.40, 0.30, score=0.6), _item(0.002, 0.0, 2.6, 0.39, 0.30, score=0.95)]
    dropped = find_duplicates(items, min_shared=0.8, same_level_m=0.02)
    assert list(dropped) == [0] and dropped[0][0] == 1


def test_level_is_measured_along_the_face_normal_on_a_tilted_surface():
    # 20 degrees tilt: 0.15 m along the face moves the centre ~5 cm in camera depth, same level
    big = _item(0.0, 0.0, 2.6, 0.5, 0.4, tilt_deg=20.0)
    offset = big.pose[:3, :3] @ np.array([0.0, 0.15, 0.0])
    small = _item(*(big.center + offset), 0.1, 0.08, tilt_deg=20.0)
    assert abs(small.center[2] - big.center[2]) > 0.04
    assert list(find_duplicates([small, big], min_shared=0.8, same_level_m=0.02)) == [0]
    lifted = _item(*(big.center + offset - 0.05 * big.pose[:3, 2]), 0.1, 0.08, tilt_deg=20.0)
    assert find_duplicates([lifted, big], min_shared=0.8, same_level_m=0.02) == {}


# Two adjacent packs' top faces on tight scene-0011, the inner one in the outer one's frame (metres):
# they share a side to within 10 um along its left end. cv2.intersectConvexConvex returned 0.0511 m^2
# for them, more than the inner face's own 0.0505 m^2 (opencv/opencv#10044), so each pack was a
# "duplicate" of its neighbour and one was dropped.
_NEIGHBOUR = np.array([[-0.13723345, 0.092311494], [0.1370621, 0.09150431],
                       [0.13760324, 0.2754402], [-0.1366923, 0.27624735]])
_FACE = np.array([[-0.13841352, -0.09232077], [0.13841352, -0.09232077],
                  [0.13841352, 0.09232077], [-0.13841352, 0.09232077]])


def test_overlap_of_faces_sharing_a_side_is_the_sliver_between_them():
    # the sliver: the neighbour's lower side runs 9 um .. 0.82 mm below the face's upper side
    sliver = 0.5 * ((0.09232077 - 0.092311494) + (0.09232077 - 0.09150431)) * (0.1370621 + 0.13723345)
    assert convex_overlap_area(_NEIGHBOUR, _FACE) == pytest.approx(sliver, rel=0.02)
    assert convex_overlap_area(_FACE, _NEIGHBOUR) == pytest.approx(sliver, rel=0.02)
    assert convex_overlap_area(_NEIGHBOUR[::-1], _FACE[::-1]) == pytest.approx(sliver, rel=0.02)


def test_overlap_area_of_disjoint_contained_and_crossing_polygons():
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    assert convex_overlap_area(square + [2.0, 0.0], square) == 0.0
    assert convex_overlap_area(square + [1.0, 0.0], square) == 0.0  # touching along a side
    assert convex_overlap_area(0.25 * square + 0.5, square) == pytest.approx(0.0625)
    assert convex_overlap_area(square + [0.5, 0.5], square) == pytest.approx(0.25)
    diamond = np.array([[0.5, -0.2], [1.2, 0.5], [0.5, 1.2], [-0.2, 0.5]])  # corners 0.2 beyond each side
    assert convex_overlap_area(diamond, square) == pytest.approx(0.98 - 4 * 0.2 * 0.2)
    assert convex_overlap_area(square[:2], square) == 0.0  # degenerate


def test_adjacent_packs_with_a_nearly_common_side_are_both_kept():
    # the two packs of tight scene-0011 whose faces are _NEIGHBOUR and _FACE, as the pipeline posed them
    left = Item(kind="shrink_wrap", size=(0.27429680065168927, 0.18393675579475358), score=0.979, pose=np.array([
        [0.0122010376, -0.9994999247, -0.0291725072, 0.1493974386],
        [-0.9996445869, -0.0128839973, 0.0233388642, -0.0023022307],
        [-0.0237030515, 0.0288773806, -0.9993018874, 2.7977295799], [0.0, 0.0, 0.0, 1.0]]))
    right = Item(kind="shrink_wrap", size=(0.2768270353780376, 0.18464154731627425), score=0.987, pose=np.array([
        [0.0092809765, -0.9995023471, -0.0301483269, 0.3331848714],
        [-0.9996943656, -0.0099651915, 0.0226245536, -0.0002886447],
        [-0.0229137283, 0.0299291346, -0.9992893515, 2.7923901681], [0.0, 0.0, 0.0, 1.0]]))
    assert shared_fraction(left, right) < 0.01 and shared_fraction(right, left) < 0.01
    assert find_duplicates([left, right], min_shared=0.8, same_level_m=0.02) == {}
