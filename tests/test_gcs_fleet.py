"""gcs.fleet, the fleet table and its keys: in memory, with frames built by pymavlink."""

import math
from dataclasses import replace

import pytest

from gcs import actions, fleet, keys
from gcs.fleetview import render_fleet
from gcs.keys import UiState
from gcs.mav import mavlink


def _decode(sysid: int, build) -> object:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    return mavlink.MAVLink(None).parse_buffer(build(mav).pack(mav))[0]


def _heartbeat(sysid: int, armed: bool = False):
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    return _decode(sysid, lambda m: m.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, base,
                                                       (4 << 16) | (3 << 24), mavlink.MAV_STATE_STANDBY))


def _position(sysid: int, north: float):
    return _decode(sysid, lambda m: m.local_position_ned_encode(1000, north, 0.0, -1.0, 0.0, 0.0, 0.0))


def test_each_system_gets_its_own_state_and_row():
    view = fleet.FleetView(0.0)
    fleet.apply(view, _position(2, 5.0), 0.1)  # before its heartbeat: not a vehicle yet
    for sysid in (3, 1, 2):
        fleet.apply(view, _heartbeat(sysid, armed=sysid == 2), 0.2, ("127.0.0.1", 40000))
    fleet.apply(view, _position(2, 7.5), 0.3, ("127.0.0.1", 40000))
    rows = fleet.rows(view, 1.2)
    assert [r.system_id for r in rows] == [1, 2, 3]
    assert [r.armed for r in rows] == [False, True, False]
    assert rows[1].north_m == pytest.approx(7.5) and math.isnan(rows[0].north_m)
    assert rows[0].link_age_s == pytest.approx(1.0)
    assert view.conflicts == set()


def test_one_system_id_from_two_sources_is_a_conflict_and_an_old_source_is_not():
    view = fleet.FleetView(0.0)
    fleet.apply(view, _heartbeat(4), 0.0, ("127.0.0.1", 40000))
    fleet.apply(view, _heartbeat(5), 0.0, ("127.0.0.1", 40000))
    fleet.apply(view, _heartbeat(5), fleet.CONFLICT_WINDOW_S + 1.0, ("127.0.0.1", 40001))  # moved, not two
    assert view.conflicts == set()
    fleet.apply(view, _heartbeat(4), 1.0, ("127.0.0.1", 40002))
    assert view.conflicts == {(0, 4)}
    screen = render_fleet(view, UiState(), 2.0, 120, 20)
    text = "\n".join(str(line) for line in screen.renderables)
    assert "CONFLICT" in text and "fleet of 2 vehicles" in text


def test_fleet_table_pages_to_the_selected_row():
    view = fleet.FleetView(0.0)
    for sysid in range(1, 31):
        fleet.apply(view, _heartbeat(sysid), 0.0)
    screen = render_fleet(view, UiState(selected=25), 0.0, 100, 15)
    text = "\n".join(str(line) for line in screen.renderables)
    assert "page 3/3" in text and ">    26" in text and "    1  " not in text


def test_fleet_keys_select_and_focus():
    ui = UiState()
    ui, action = keys.on_key(ui, "j")
    ui, action = keys.on_key(ui, keys.DOWN[1])
    assert ui.selected == 2 and action is None
    ui, action = keys.on_key(ui, "\r")
    assert action == actions.Focus(2) and not ui.fleet_table
    ui, _ = keys.on_key(ui, keys.TAB)
    assert ui.fleet_table


def test_fleet_goto_file():
    entries = actions.parse_fleet_goto("# sysid N E D\n1 1 0 -1\n3 0 2 -2 90\n2:5 4 0 -3\n1:1 0 0 -1\n", "f")
    assert entries == [((0, 1), actions.Goto(1.0, 0.0, -1.0)), ((0, 3), actions.Goto(0.0, 2.0, -2.0, 90.0)),
                       ((2, 5), actions.Goto(4.0, 0.0, -3.0)), ((1, 1), actions.Goto(0.0, 0.0, -1.0))]
    for text, what in (("0 1 0 -1", "within 1-254"), ("1 1 0 -1\n1 2 0 -1", "twice"), ("x 1 2 3", "integer"),
                       ("", "no 'SYSID"), ("2 1 2", "line 1"), ("1:1 1 0 -1\n1:1 2 0 -1", "1:1 given twice"),
                       ("0:1 1 0 -1\n1 2 0 -1", "0:1 given twice"), ("-1:3 1 0 -1", "0 or more"),
                       ("a:3 1 0 -1", "integer"), ("1:255 1 0 -1", "within 1-254")):
        with pytest.raises(actions.InputError, match=what):
            actions.parse_fleet_goto(text, "f")


def _frames(sysid: int, *builds) -> list:
    """Several messages of one system, decoded, with consecutive sequence numbers."""
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    parser = mavlink.MAVLink(None)
    out = []
    for build in builds:
        out += parser.parse_buffer(build(mav).pack(mav))
        mav.seq = (mav.seq + 1) % 256
    return out


def test_the_same_system_id_on_two_links_is_two_vehicles_not_a_conflict():
    view = fleet.FleetView(0.0)
    fleet.apply(view, _heartbeat(5), 0.0, ("127.0.0.1", 40000), link=0)
    fleet.apply(view, _heartbeat(5, armed=True), 0.0, ("127.0.0.1", 40001), link=1)
    fleet.apply(view, _position(5, 3.0), 0.1, ("127.0.0.1", 40001), link=1)
    assert sorted(view.states) == [(0, 5), (1, 5)] and view.conflicts == set()
    by_key = {r.key: r for r in fleet.rows(view, 0.5)}
    assert by_key[(1, 5)].armed and by_key[(1, 5)].north_m == pytest.approx(3.0) and by_key[(1, 5)].link == 1
    assert not by_key[(0, 5)].armed and math.isnan(by_key[(0, 5)].north_m)
    screen = render_fleet(view, UiState(), 0.5, 120, 20)
    text = "\n".join(str(line) for line in screen.renderables)
    assert "on 2 links" in text and "link" in text.splitlines()[1]


def _row(sysid: int, mode: str = "HOLD", armed: bool = False, error: float = math.nan, sigma: float = math.nan,
         age: float | None = 0.5, link: int = 0) -> fleet.Row:
    return fleet.Row(sysid, mode, armed, 0.0, 0.0, 0.0, error, sigma, age, False, link)


def test_sorts_and_filters_of_the_fleet_table(monkeypatch):
    table_rows = [_row(3, "OFFBOARD", True, 0.5, 0.2, 0.1), _row(1, "HOLD", False, 0.1, 0.2, 7.0),
                  _row(2, "HOLD", True, age=None, link=1), _row(1, "LAND", False, 0.3, 0.1, 0.2, link=1)]
    monkeypatch.setattr(fleet, "rows", lambda view, now_s: list(table_rows))
    view = fleet.FleetView(0.0)

    def order(**how):
        return [r.key for r in fleet.table(view, 0.0, **how)]

    assert order(sort="id") == [(0, 3), (0, 1), (1, 2), (1, 1)]  # rows() already gives key order
    assert order(sort="mode") == [(0, 1), (1, 2), (1, 1), (0, 3)]
    assert order(sort="armed") == [(0, 3), (1, 2), (0, 1), (1, 1)]
    assert order(sort="link age") == [(1, 2), (0, 1), (1, 1), (0, 3)]
    assert order(sort="error/2σ") == [(1, 1), (0, 3), (0, 1), (1, 2)]  # 3.0, 2.5, 0.5, unknown
    assert order(keep="armed") == [(0, 3), (1, 2)]
    assert order(keep="disarmed") == [(0, 1), (1, 1)]
    assert order(keep="stale link") == [(0, 1), (1, 2)]  # 7 s > the timeout, and never heard
    assert order(keep="outside 2σ") == [(0, 3), (1, 1)]
    assert order(mode="HOLD") == [(0, 1), (1, 2)]
    assert order(keep="armed", mode="HOLD", sort="id") == [(1, 2)]


def test_sort_filter_and_page_keys():
    ui = UiState(page_rows=10)
    ui, _ = keys.on_key(ui, keys.PAGE_DOWN[1])
    assert ui.selected == 10
    ui, _ = keys.on_key(ui, "n")
    ui, _ = keys.on_key(ui, "b")
    ui, _ = keys.on_key(ui, keys.PAGE_UP[1])
    assert ui.selected == 0
    sorts = []
    for _ in keys.SORT_ORDER:
        ui, _ = keys.on_key(ui, "s")
        sorts.append(ui.sort)
    assert sorts == list(keys.SORT_ORDER[1:]) + ["id"] and set(keys.SORT_ORDER) == set(fleet.SORTS)
    filters = []
    for _ in keys.FILTER_ORDER:
        ui, _ = keys.on_key(ui, "f")
        filters.append(ui.filter)
    assert filters == list(keys.FILTER_ORDER[1:]) + ["all"] and set(keys.FILTER_ORDER) == set(fleet.FILTERS)
    ui, action = keys.on_key(ui, "o")
    assert action == actions.NextModeFilter()
    ui, _ = keys.on_key(ui, "m")
    assert ui.map
    focused, _ = keys.on_key(replace(ui, fleet_table=False), "s")
    assert focused.sort == ui.sort, "the fleet keys act on the table only"


def test_pages_through_a_thousand_vehicles_on_four_links():
    view = fleet.FleetView(0.0)
    for link in range(4):
        for sysid in range(1, 251):
            fleet.apply(view, _heartbeat(sysid), 0.0, link=link)
    assert len(view.states) == 1000
    height = 40
    size = fleet_view_per_page(height)
    screen = render_fleet(view, UiState(selected=999), 0.0, 120, height)
    text = "\n".join(str(line) for line in screen.renderables)
    pages = (1000 + size - 1) // size
    assert f"page {pages}/{pages}" in text and ">    3   250" in text and "fleet of 1000 vehicles on 4 links" in text
    screen = render_fleet(view, UiState(selected=size), 0.0, 120, height)
    lines = [str(line) for line in screen.renderables]
    assert f"page 2/{pages}" in lines[-2] and lines[3].startswith(">    0  ")  # row size+1: link 0


def fleet_view_per_page(height: int) -> int:
    from gcs.fleetview import per_page
    return per_page(height)


HOME = (47.397742, 8.545594, 488.0)


def _placed_vehicle(view, link: int, sysid: int, home_north_m: float, north_m: float, east_m: float,
                    truth_off_m: float, now_s: float = 1.0):
    """A vehicle with a home home_north_m north of HOME, its estimate at (north_m, east_m) of its home,
    its truth truth_off_m further north, and a 2-sigma of 0.2 m on each axis (ODOMETRY)."""
    lat = HOME[0] + math.degrees(home_north_m / 6378137.0)
    pose_cov = [0.0] * 21
    for index in (0, 6, 11, 15, 18, 20):
        pose_cov[index] = 0.01
    truth_lat = lat + math.degrees((north_m + truth_off_m) / 6378137.0)
    truth_lon = HOME[1] + math.degrees(east_m / (6378137.0 * math.cos(math.radians(lat))))
    for msg in _frames(
            sysid,
            lambda m: m.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 3),
            lambda m: m.home_position_encode(int(lat * 1e7), int(HOME[1] * 1e7), int(HOME[2] * 1e3), 0, 0, 0,
                                             [1, 0, 0, 0], 0, 0, 0),
            lambda m: m.odometry_encode(1_000_000, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD,
                                        north_m, east_m, -1.0, [1, 0, 0, 0], 0, 0, 0, 0, 0, 0, pose_cov,
                                        [math.nan] * 21, 0, 0, 100),
            lambda m: m.hil_state_quaternion_encode(1_000_000, [1, 0, 0, 0], 0, 0, 0, int(truth_lat * 1e7),
                                                    int(truth_lon * 1e7), int((HOME[2] + 1.0) * 1e3),
                                                    0, 0, 0, 0, 0, 0, 0, 0)):
        fleet.apply(view, msg, now_s, link=link)


def test_map_places_vehicles_on_a_common_origin_marks_the_focused_and_colours_the_outliers():
    from gcs.fleetmap import fleet_map, placements
    view = fleet.FleetView(0.0)
    _placed_vehicle(view, 0, 1, 0.0, 0.0, 0.0, 0.0)      # at the origin, truth = estimate
    _placed_vehicle(view, 0, 2, 100.0, 0.0, 50.0, 1.0)   # 100 m north, 50 m east; 1 m error > 2σ 0.35 m
    _placed_vehicle(view, 1, 2, 0.0, 20.0, 100.0, 0.0)   # same id on link 1: 20 m north, 100 m east
    fleet.apply(view, _heartbeat(9), 1.0, link=1)         # no home: not placed
    placed, missing = placements(view, 1.0)
    where = {p.key: (round(p.north_m, 1), round(p.east_m, 1), p.outside_two_sigma) for p in placed}
    assert where == {(0, 1): (0.0, 0.0, False), (0, 2): (100.0, 50.0, True), (1, 2): (20.0, 100.0, False)}
    assert missing == 1
    lines = fleet_map(view, (1, 2), 1.0, 100, 12)
    assert len(lines) == 12 and all(line.cell_len <= 100 for line in lines)
    grid = [line.plain for line in lines[1:]]
    cells = {(r, c): ch for r, text in enumerate(grid) for c, ch in enumerate(text) if ch != " "}
    assert sorted(cells.values()) == ["@", "•", "•"]
    (top, top_col), = [rc for rc, ch in cells.items() if rc[0] == min(r for r, _ in cells)]
    assert cells[(top, top_col)] == "•"  # the northmost is (0, 2)
    at = {ch: rc for rc, ch in cells.items() if ch == "@"}["@"]
    bottom = max(cells)[0]
    assert at[1] == max(c for _, c in cells) and at[0] < bottom  # the focused one: east of all, north of (0, 1)
    styles = {str(span.style) for line in lines[1:] for span in line.spans if line.plain[span.start:span.end].strip()}
    red_rows = [i for i, line in enumerate(lines[1:]) for span in line.spans if span.style == "bold red"]
    assert red_rows == [top] and "bold reverse" in styles
    assert "1 not placed" in lines[0].plain and "1 outside 2σ" in lines[0].plain


def _cell_styles(lines) -> dict:
    """(row, column) -> (character, style) of every non-blank cell of the map's grid lines."""
    out = {}
    for row, line in enumerate(lines):
        for column, char in enumerate(line.plain):
            if char != " ":
                style = [str(s.style) for s in line.spans if s.start <= column < s.end]
                out[(row, column)] = (char, style[-1] if style else "")
    return out


def test_map_dims_stale_vehicles_and_sits_beside_the_table_on_a_wide_terminal():
    from gcs.fleetmap import fleet_map
    view = fleet.FleetView(0.0)
    _placed_vehicle(view, 0, 1, 0.0, 0.0, 0.0, 0.0, now_s=0.0)
    _placed_vehicle(view, 0, 2, 50.0, 0.0, 0.0, 0.0, now_s=9.0)
    lines = fleet_map(view, None, 10.0, 30, 10)
    marks = _cell_styles(lines[1:])
    assert sorted(marks.values()) == [("•", ""), ("•", "dim")]
    assert marks[min(marks)] == ("•", ""), "the fresh one (heard at 9 s) is the northern one"
    wide = render_fleet(view, UiState(map=True), 10.0, 170, 20)
    text = [str(line) for line in wide.renderables]
    assert "│" in text[1] and "map: north" in text[1] and "sysid" in text[1]
    narrow = render_fleet(view, UiState(map=True), 10.0, 80, 20)
    text = [str(line) for line in narrow.renderables]
    assert "map: north" in text[1] and not any("sysid" in t for t in text)


class TwoLinkSource:
    """In memory: messages handed in per link (tagged with gcs_link as gcs.link.Link does),
    and every send recorded with its link."""

    can_send = True
    finished = False
    signing = False

    def __init__(self):
        self.now_s = 0.0
        self.inbox: list = []
        self.sent: list = []

    def clock(self) -> float:
        return self.now_s

    def give(self, link: int, messages) -> None:
        for msg in messages:
            msg.gcs_link = link
            self.inbox.append((self.now_s, msg))

    def receive(self) -> list:
        out, self.inbox = self.inbox, []
        return out

    @staticmethod
    def fds() -> list:
        return []

    def send(self, message, target_system: int, target_component: int, link: int = 0) -> None:
        self.sent.append((link, target_system, type(message).__name__, message))


def _monitor(goto=()):
    from gcs.runner import Monitor, RunOptions
    source = TwoLinkSource()
    monitor = Monitor(source, RunOptions(title="t", connect="a b", links=["udpin:a:1", "udpin:b:2"],
                                         fleet_goto=list(goto)))
    return source, monitor


def test_commands_go_out_on_the_focused_vehicles_link_only_and_each_link_gets_a_heartbeat():
    source, monitor = _monitor()
    for link in (0, 1):
        for sysid in (1, 2):
            source.give(link, [_heartbeat(sysid, armed=(link, sysid) == (1, 2))])
    monitor.step()
    assert sorted(monitor.fleet.states) == [(0, 1), (0, 2), (1, 1), (1, 2)]
    beats = {link for link, _, kind, _ in source.sent if kind == "GcsHeartbeat"}
    assert beats == {0, 1}
    ids = [r.system_id for r in monitor.table()]
    assert ids == [1, 2, 1, 2], "the followed vehicle's row shows its own id (its state follows 'the first heard')"
    monitor.on_key("s")
    monitor.on_key("s")  # sorted by armed: (1, 2) first
    monitor.on_key("\r")
    assert monitor.focused_key() == (1, 2) and monitor.state is monitor.fleet.states[(1, 2)]
    source.sent.clear()
    source.now_s = 0.5
    monitor.on_key("l")  # land
    monitor.step()
    commands = [(link, target) for link, target, kind, _ in source.sent if kind == "CommandLong"
                and _.command == mavlink.MAV_CMD_NAV_LAND]
    assert commands == [(1, 2)]
    source.now_s = 1.0
    source.give(1, [_position(2, 4.0)])
    source.give(0, [_position(2, -4.0)])
    monitor.step()
    assert monitor.state.estimate[0] == pytest.approx(4.0)
    assert monitor.fleet.states[(0, 2)].estimate[0] == pytest.approx(-4.0)
    sections = {(s["link_index"], s["system_id"]): s for s in monitor.summary()["fleet"]}
    assert sorted(sections) == [(0, 1), (0, 2), (1, 1), (1, 2)]
    assert sections[(1, 2)]["connect"] == "udpin:b:2" and sections[(1, 2)]["vehicle"]["armed"]
    assert sections[(0, 2)]["final"]["estimate_ned_m"][0] == pytest.approx(-4.0)


def test_fleet_goto_flies_the_vehicle_of_its_link_and_homes_are_asked_per_vehicle():
    source, monitor = _monitor(goto=[((1, 2), actions.Goto(1.0, 0.0, -1.0))])
    for link in (0, 1):
        for sysid in (1, 2):
            source.give(link, [_heartbeat(sysid)])
    monitor.step()
    setpoints = {(link, target) for link, target, kind, _ in source.sent if kind == "PositionTarget"}
    assert setpoints == {(1, 2)}
    homes = sorted((link, target) for link, target, kind, message in source.sent if kind == "CommandLong"
                   and message.command == mavlink.MAV_CMD_REQUEST_MESSAGE
                   and message.params[0] == mavlink.MAVLINK_MSG_ID_HOME_POSITION)
    assert (0, 2) in homes and (1, 1) in homes and (1, 2) in homes
    assert monitor.exit_code() == 0
    source, monitor = _monitor(goto=[((1, 3), actions.Goto(1.0, 0.0, -1.0))])
    source.give(0, [_heartbeat(3)])
    monitor.step()
    assert monitor.exit_code() == 1, "system 3 of link 1 was never heard (link 0's is another vehicle)"


def test_mode_filter_cycles_through_the_modes_the_fleet_is_in():
    source, monitor = _monitor()
    source.give(0, [_heartbeat(1)])
    source.give(1, [_heartbeat(1)])
    monitor.step()
    mode = monitor.fleet.states[(0, 1)].vehicle.mode
    monitor.on_key("o")
    assert monitor.ui.mode_filter == mode and len(monitor.table()) == 2
    monitor.on_key("o")
    assert monitor.ui.mode_filter == ""
