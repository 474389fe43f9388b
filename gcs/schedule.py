"""Schedule files for --schedule: timed offboard setpoints.

One setpoint a line: `T_S N E D [YAW_DEG]`, separated by spaces or commas. T_S is seconds after the
vehicle is first seen (non-decreasing down the file), N E D the local NED position (m), YAW_DEG the
yaw (deg; left out = free). '#' starts a comment; blank lines are skipped. Example:

    # t  north  east  down  yaw
    0    0      0     -1
    8    1      0     -1    90
"""

from gcs import actions

MAX_TIME_S = 86400.0


def parse_schedule(text: str, name: str = "schedule") -> list[tuple[float, actions.Goto]]:
    """(time s, goto) entries; raises actions.InputError naming the line for anything wrong."""
    entries: list[tuple[float, actions.Goto]] = []
    for number, raw in enumerate(text.splitlines(), start=1):
        words = raw.split("#", 1)[0].replace(",", " ").split()
        if not words:
            continue
        try:
            time_s = float(words[0])
            if not 0.0 <= time_s <= MAX_TIME_S:
                raise actions.InputError(f"time must be between 0 and {MAX_TIME_S:g} s, got {words[0]}")
            if entries and time_s < entries[-1][0]:
                raise actions.InputError(f"times must not decrease ({time_s:g} s after {entries[-1][0]:g} s)")
            entries.append((time_s, actions.goto_from_words(words[1:])))
        except ValueError as error:
            reason = str(error) if isinstance(error, actions.InputError) else f"time must be a number, got {words[0]!r}"
            raise actions.InputError(f"{name} line {number}: {reason}") from None
    if not entries:
        raise actions.InputError(f"{name} has no setpoints")
    return entries
