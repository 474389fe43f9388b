"""The screen's mission panel: upload, progress, the distance to the current item, the items.

Pure: rich Text lines from the state. Item positions in local NED (m) via gcs.missionstate.
"""

from rich.text import Text

from gcs.missionstate import distance_to, has_mission, item_ned
from gcs.model import GcsState
from gcs.names import enum_name
from gcs.viewparts import _line, fmt


def mission_lines(state: GcsState, limit: int) -> list[Text]:
    """At most limit lines; none without a mission (ours, or one the vehicle reports)."""
    mission = state.mission
    if not has_mission(mission):
        return []
    progress = "-" if mission.mission_state is None else enum_name("MISSION_STATE", mission.mission_state)
    total = mission.total if mission.total not in (None, 0xFFFF) else len(mission.items)
    current = "-" if mission.current is None else str(mission.current)
    distance = distance_to(state, mission.current)
    lines = [_line(f"upload {mission.upload} · {progress} · item {current} of {total} · distance "
                   f"{'-' if distance is None else fmt(distance, 2) + ' m'}")]
    reached = {r.seq: r for r in mission.reached}
    room = max(0, limit - 1)
    first = max(0, min((mission.current or 0) - room // 2, len(mission.items) - room))
    for seq in range(first, min(len(mission.items), first + room)):
        item = mission.items[seq]
        where = item_ned(item, state.home)
        place = "" if where is None else f"N {fmt(where[0], 1)} E {fmt(where[1], 1)} D {fmt(where[2], 1)}"
        done = reached.get(seq)
        note = "" if done is None else f"  reached {done.time_s - state.started_s:.1f} s" + \
            ("" if done.miss_m is None else f", miss {done.miss_m:.2f} m")
        marker = ">" if seq == mission.current else " "
        style = "bold cyan" if seq == mission.current else ("dim" if done is not None else "")
        lines.append(_line(f"{marker}{seq:>3} {enum_name('MAV_CMD', item.command):<20} {place}{note}", style))
    return lines
