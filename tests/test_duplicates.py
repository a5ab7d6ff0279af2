"""Items claiming one top face: the contained or worse-fitting duplicate is dropped, items
stacked above each other or merely touching are kept."""

from __future__ import annotations

import math

import numpy as np
import pytest

from framework.duplicates import find_duplicates, shared_fraction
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
