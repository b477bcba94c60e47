"""mavlink_bridge.fence: the geofence as MAVLink fence items (mission_type 1) and ArduPilot parameters."""

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mavlink_bridge.fence import (FenceFormatError, fence_from_items, fence_items, fence_params,
                                  MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION)
from mavlink_bridge.geodesy import Origin
from mavlink_bridge.items import MissionItem
from mavlink_bridge.mission_server import validate_mission_item
from planner.geofence import parse_geofence

EQUATOR = Origin(0.0, 0.0, 0.0)
CMAC = Origin(-35.363261, 149.165230, 584.0)
# WGS-84 at the equator: 1e-3 deg of latitude is M * pi/180e3 with M = a (1 - e^2) = 6,335,439.327 m,
# 1e-3 deg of longitude is a * pi/180e3 with a = 6,378,137 m
LAT_MM = 6_335_439.327 * math.pi / 180e3  # 110.574 m
LON_MM = 6_378_137.0 * math.pi / 180e3  # 111.319 m


def _fence(**kw):
    spec = {"polygon_m": [[0, 0], [LON_MM, 0], [LON_MM, LAT_MM], [0, LAT_MM]],
            "circle": {"center_m": [50, 50], "radius_m": 80.5}}
    spec.update(kw)
    return parse_geofence({k: v for k, v in spec.items() if v is not None})


def test_items_by_hand_at_the_equator():
    items = fence_items(_fence(), EQUATOR)
    assert [it.command for it in items] == [5001] * 4 + [5003]
    assert [it.seq for it in items] == [0, 1, 2, 3, 4]
    # 1e-3 deg = 10,000 degE7 along each axis; the polygon is kept counter-clockwise (E, N)
    assert [(it.x, it.y) for it in items[:4]] == [(0, 0), (0, 10_000), (10_000, 10_000), (10_000, 0)]
    assert all(it.param1 == 4.0 for it in items[:4])
    # circle centre 50 m E, 50 m N: 50 / 110.574 m per 1e-3 deg = 4521.8 -> 4522; 50 / 111.319 = 4491.6 -> 4492
    c = items[4]
    assert (c.x, c.y, c.param1) == (4522, 4492, 80.5)
    for it in items:
        assert it.mission_type == 1 and it.frame == 0 and it.current == 0 and it.autocontinue == 0
        assert it.param2 == 0.0 and it.param3 == 0.0 and it.param4 == 0.0 and it.z == 0.0
        assert validate_mission_item(it) == 0  # the emulated vehicle accepts them


def test_decode_by_hand_at_the_equator():
    back = fence_from_items(fence_items(_fence(), EQUATOR), EQUATOR)
    # degE7 steps are 1.1 cm: the decoded vertices are within a centimetre of the planned ones
    np.testing.assert_allclose(back.polygon_m, [[0, 0], [LON_MM, 0], [LON_MM, LAT_MM], [0, LAT_MM]], atol=0.006)
    np.testing.assert_allclose(back.circle_center_m, [50, 50], atol=0.006)
    assert back.circle_radius_m == 80.5
    assert back.min_alt_m is None and back.max_alt_m is None


def test_polygon_only_and_circle_only():
    poly = fence_items(_fence(circle=None), CMAC)
    assert [it.command for it in poly] == [MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION] * 4
    assert fence_from_items(poly, CMAC).circle_center_m is None
    circ = fence_items(_fence(polygon_m=None), CMAC)
    assert [it.command for it in circ] == [MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION]
    back = fence_from_items(circ, CMAC)
    assert back.polygon_m is None and back.circle_radius_m == 80.5
    assert fence_items(None, CMAC) == () and fence_from_items((), CMAC) is None


def test_clockwise_items_come_back_counter_clockwise():
    items = fence_items(_fence(circle=None), CMAC)
    cw = tuple(replace(it, seq=k) for k, it in enumerate(reversed(items)))
    back = fence_from_items(cw, CMAC)
    np.testing.assert_allclose(back.polygon_m, fence_from_items(items, CMAC).polygon_m, atol=1e-9)
    assert np.all(back.outside_m([[1.0, 1.0]]) < 0)  # inside: the half-planes face the right way


def test_params_only_what_the_fence_sets():
    assert fence_params(None) == {}
    assert fence_params(_fence()) == {"FENCE_ENABLE": 1, "FENCE_TYPE": 4}
    assert fence_params(_fence(max_alt_m=150)) == {"FENCE_ENABLE": 1, "FENCE_TYPE": 5, "FENCE_ALT_MAX": 150.0}
    assert fence_params(_fence(min_alt_m=20, max_alt_m=150)) == {"FENCE_ENABLE": 1, "FENCE_TYPE": 13,
                                                                  "FENCE_ALT_MAX": 150.0, "FENCE_ALT_MIN": 20.0}


def _item(seq, command, param1=4.0, **kw):
    return MissionItem(seq, kw.pop("frame", 0), command, param1=param1, x=kw.pop("x", seq * 1000),
                       y=kw.pop("y", seq * 500), mission_type=kw.pop("mission_type", 1), **kw)


@pytest.mark.parametrize("items, message", [
    ([_item(0, 5001, mission_type=0)], "fence item 0: mission_type 0"),
    ([_item(1, 5001)], "seq 1; expected 0"),
    ([_item(0, 5002)], "exclusion polygon"),
    ([_item(0, 5000)], "return point"),
    ([_item(0, 16)], "command 16"),
    ([_item(0, 5001, frame=2)], "frame 2"),
    ([_item(0, 5001, param1=2.0)], "vertex count"),
    ([_item(0, 5001, param1=3.0), _item(1, 5001, param1=4.0)], "differs"),
    ([_item(0, 5001, param1=3.0), _item(1, 5001, param1=3.0)], "ends after 2 of its 3"),
    ([_item(0, 5001, param1=3.0), _item(1, 5003, param1=10.0)], "circle after 1 of the polygon's 3"),
    ([_item(0, 5003, param1=-1.0)], "radius"),
    ([_item(0, 5003, param1=5.0), _item(1, 5003, param1=5.0)], "second inclusion circle"),
    ([_item(k, 5001, param1=3.0) for k in range(6)], "fence item 3: a second inclusion polygon"),
])
def test_bad_items_are_named(items, message):
    with pytest.raises(FenceFormatError, match=message):
        fence_from_items(items, CMAC)


@st.composite
def fences(draw):
    """A convex polygon (vertices on a circle at increasing angles) and/or a circle, in metres."""
    kind = draw(st.sampled_from(["polygon", "circle", "both"]))
    spec = {}
    if kind != "circle":
        n = draw(st.integers(3, 12))
        r = draw(st.floats(20.0, 5000.0))
        cx, cy = draw(st.floats(-2000, 2000)), draw(st.floats(-2000, 2000))
        gaps = draw(st.lists(st.floats(0.2, 1.0), min_size=n, max_size=n))
        angles = np.cumsum(gaps) / np.sum(gaps) * 2 * np.pi
        spec["polygon_m"] = [[cx + r * math.cos(a), cy + r * math.sin(a)] for a in angles]
    if kind != "polygon":
        spec["circle"] = {"center_m": [draw(st.floats(-3000, 3000)), draw(st.floats(-3000, 3000))],
                          "radius_m": draw(st.floats(1.0, 20000.0))}
    return parse_geofence(spec)


@settings(max_examples=80, deadline=None, derandomize=True, database=None)
@given(fences(), st.sampled_from([CMAC, EQUATOR, Origin(64.1, -21.9, 30.0)]))
def test_items_round_trip(fence, origin):
    items = fence_items(fence, origin)
    back = fence_from_items(items, origin)
    # the wire rounds positions to degE7 (<= 0.56 cm per axis) and the radius to float32
    if fence.polygon_m is None:
        assert back.polygon_m is None
    else:
        np.testing.assert_allclose(back.polygon_m, fence.polygon_m, atol=0.01)
    if fence.circle_center_m is None:
        assert back.circle_center_m is None
    else:
        np.testing.assert_allclose(back.circle_center_m, fence.circle_center_m, atol=0.01)
        assert back.circle_radius_m == pytest.approx(fence.circle_radius_m, rel=1e-7)
    # and encoding what came back gives the same items: the decoder is the encoder's inverse
    assert fence_items(back, origin) == items
