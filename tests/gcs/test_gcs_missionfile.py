"""gcs-monitor's mission file parsers: QGC .plan JSON and QGC WPL 110."""

import json
import math

import pytest

from gcs.actions import InputError
from gcs.mav import mavlink as M
from gcs.missionfile import parse_mission

PLAN = {"fileType": "Plan", "version": 1, "mission": {"version": 2, "items": [
    {"type": "SimpleItem", "command": 22, "frame": 3, "autoContinue": True, "params": [0, 0, 0, None, 47.1, 8.2, 5]},
    {"type": "SimpleItem", "command": 16, "frame": 3, "autoContinue": True, "params": [2, 0.5, 0, 90, 47.2, 8.3, 6]},
    {"type": "SimpleItem", "command": 178, "frame": 2, "autoContinue": True, "params": [1, 3, -1, 0, 0, 0, 0]},
]}}


def test_plan_json_items_and_wire_encoding():
    items = parse_mission(json.dumps(PLAN), "a.plan")
    assert [i.command for i in items] == [22, 16, 178]
    assert math.isnan(items[0].params[3]) and items[1].params == (2, 0.5, 0, 90)
    assert items[1].wire() == (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 472000000, 83000000, 6.0)
    assert items[2].wire()[0] == M.MAV_FRAME_MISSION


def test_wpl_items():
    text = "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47.1\t8.2\t488\t1\n1\t0\t3\t16\t0\t1\t0\t0\t47.2\t8.3\t5\t1\n"
    items = parse_mission(text, "a.waypoints")
    assert [(i.frame, i.x, i.z) for i in items] == [(0, 47.1, 488.0), (3, 47.2, 5.0)]
    assert items[0].wire()[0] == M.MAV_FRAME_GLOBAL_INT


@pytest.mark.parametrize("text, words", [
    ("QGC WPL 100\n", "first line"),
    ("QGC WPL 110\n0 1 3 16 0 0 0 0 47 8\n", "10 fields"),
    ("QGC WPL 110\n1\t1\t3\t16\t0\t0\t0\t0\t47\t8\t5\t1\n", "expected 0"),
    ("QGC WPL 110\n0\t1\t3\t16\t0\t0\t0\t0\t97\t8\t5\t1\n", "latitude 97"),
    ("QGC WPL 110\n0\t1\t3\t16\tx\t0\t0\t0\t47\t8\t5\t1\n", "not a number"),
    ("QGC WPL 110\n", "no items"),
    ('{"fileType": "Plan", "mission": {"items": [{"type": "ComplexItem", "complexItemType": "survey"}]}}', "survey"),
    ('{"fileType": "KML"}', "not a QGroundControl plan"),
    ("{nope", "not JSON"),
])
def test_bad_files_say_where_and_why(text, words):
    with pytest.raises(InputError) as why:
        parse_mission(text, "f")
    assert words in str(why.value) and str(why.value).startswith("f")
