"""The small pieces the screen is made of: number formats, sparkline, and the lines of each panel.

Pure functions of the state (and the UI state); each returns rich Text lines.
"""

import math

from rich.text import Text

from gcs import linkstats
from gcs.commandlog import ACCEPTED
from gcs.mav import mavlink
from gcs.model import GcsState
from gcs.names import enum_name
from sitl.mav.protocol import HEARTBEAT_TIMEOUT_S

SPARK_LEVELS = "▁▂▃▄▅▆▇█"
TOP_RATES = 8
COMPILING_NOTICE = "vehicle compiling its kernels, first run after install"
"""Under the vehicle line while the vehicle says it compiles (GcsState.vehicle_compiling)."""


def fmt(value: float, digits: int, signed: bool = False) -> str:
    """A number for a table cell; '-' when unknown."""
    if value is None or not math.isfinite(value):
        return "-"
    return f"{value:+.{digits}f}" if signed else f"{value:.{digits}f}"


def sparkline(values: list[float], cells: int) -> str:
    """|values| as a bar per cell (the largest |value| of that stretch), scaled to the overall largest.

    Ends with the scale; empty when there are no values.
    """
    if not values:
        return ""
    magnitudes = [abs(v) for v in values]
    per_cell = max(1, math.ceil(len(magnitudes) / cells))
    buckets = [max(magnitudes[i:i + per_cell]) for i in range(0, len(magnitudes), per_cell)]
    top = max(buckets)
    if top <= 0.0:
        return SPARK_LEVELS[0] * len(buckets)
    bars = "".join(SPARK_LEVELS[min(len(SPARK_LEVELS) - 1, int(b / top * (len(SPARK_LEVELS) - 1) + 0.5))]
                   for b in buckets)
    return f"{bars} {top:.3g}"


def distance_m(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    """Euclidean distance between the first three entries of two NED tuples (m)."""
    return math.sqrt(sum((a[i] - b[i]) ** 2 for i in range(3)))


def _line(*parts, style: str = "") -> Text:
    """One screen line from Text.assemble parts: never wraps, ends in an ellipsis when too long."""
    text = Text.assemble(*parts, style=style)
    text.no_wrap, text.overflow = True, "ellipsis"
    return text


def _vehicle_line(state: GcsState, now_s: float) -> Text:
    vehicle = state.vehicle
    age_s = linkstats.heartbeat_age_s(state.link, now_s)
    if state.link.lost:
        return _line(f"LINK LOST: no heartbeat for {age_s:.1f} s (timeout {HEARTBEAT_TIMEOUT_S} s); "
                     f"waiting for system {vehicle.system_id} to come back", style="bold white on red")
    armed = Text("ARMED", style="bold red") if vehicle.armed else Text("disarmed", style="green")
    return _line(
        (vehicle.mode or "?", "bold cyan"), " · ", armed,
        " · ", (enum_name("MAV_LANDED_STATE", vehicle.landed_state), "bold"),
        f" · heartbeat {age_s:.1f} s ago · system {vehicle.system_id} component {vehicle.component_id}"
        f" · {enum_name('MAV_TYPE', vehicle.mav_type)} · {enum_name('MAV_AUTOPILOT', vehicle.autopilot)}"
        f" · {enum_name('MAV_STATE', vehicle.system_status)}")


BATTERY_STYLES = {mavlink.MAV_BATTERY_CHARGE_STATE_LOW: "bold yellow",
                  mavlink.MAV_BATTERY_CHARGE_STATE_CRITICAL: "bold white on red",
                  mavlink.MAV_BATTERY_CHARGE_STATE_EMERGENCY: "bold white on red"}


def battery_text(state: GcsState) -> str:
    """'battery 15.87 V · 16.4 A · 87 % · 650 mAh used · 16.3 min left · OK', or '' before any report."""
    b = state.battery
    if b is None:
        return ""
    parts = [f"battery {fmt(b.voltage_v, 2)} V", f"{fmt(b.current_a, 1)} A", f"{fmt(b.remaining_pct, 0)} %"]
    if math.isfinite(b.consumed_mah):
        parts.append(f"{b.consumed_mah:.0f} mAh used")
    if math.isfinite(b.time_left_s):
        parts.append(f"{b.time_left_s / 60.0:.1f} min left")
    if b.charge_state:
        parts.append(enum_name("MAV_BATTERY_CHARGE_STATE", b.charge_state))
    return " · ".join(parts)


def battery_line(state: GcsState) -> Text | None:
    """The battery as one screen line (styled by its charge state), None before any report."""
    if state.battery is None:
        return None
    return _line(battery_text(state), style=BATTERY_STYLES.get(state.battery.charge_state, ""))


def status_lines(state: GcsState, now_s: float, title: str) -> list[Text]:
    """Title, then the vehicle line, or what the monitor is waiting for; then, while the vehicle
    compiles its kernels, COMPILING_NOTICE."""
    lines = [_line(title, style="bold")]
    if state.vehicle is None:
        heard = state.link.other_messages + state.link.bad_frames
        detail = ("nothing received yet" if heard == 0 else
                  f"received {state.link.other_messages} messages from non-vehicles and "
                  f"{state.link.bad_frames} bad frames, no autopilot heartbeat")
        lines.append(_line(f"Waiting for a vehicle HEARTBEAT ({detail}). Ctrl-C or q quits.", style="bold yellow"))
    else:
        lines.append(_vehicle_line(state, now_s))
    if state.vehicle_compiling(now_s):
        lines.append(_line(COMPILING_NOTICE, style="yellow"))
    return lines


def _ned(values: tuple[float, ...], yaw_rad: float | None = None) -> str:
    text = f"N {fmt(values[0], 3)} E {fmt(values[1], 3)} D {fmt(values[2], 3)}"
    if yaw_rad is not None:
        text += "  yaw " + ("free" if not math.isfinite(yaw_rad) else f"{math.degrees(yaw_rad):.1f}°")
    return text


def setpoint_lines(state: GcsState, ui) -> list[Text]:
    """The vehicle's reported setpoint against the estimated and true position, and our stream."""
    setpoint = state.setpoint
    lines = []
    if setpoint is None:
        lines.append(_line("target    none reported (POSITION_TARGET_LOCAL_NED)", style="dim"))
    else:
        target = (setpoint.north_m, setpoint.east_m, setpoint.down_m)
        lines.append(_line("target    " + _ned(target, setpoint.yaw_rad)))
    lines.append(_line("estimate  " + _ned(state.estimate, state.estimate[5])))
    lines.append(_line("truth     " + _ned(state.truth, state.truth[5])))
    if setpoint is not None:
        target = (setpoint.north_m, setpoint.east_m, setpoint.down_m)
        lines.append(_line(f"distance  {fmt(distance_m(state.estimate, target), 3)} m (estimate), "
                          f"{fmt(distance_m(state.truth, target), 3)} m (truth)"))
    if ui.streaming is None:
        lines.append(_line("stream    off", style="dim"))
    else:
        north_m, east_m, down_m, yaw_deg = ui.streaming
        yaw = "free" if yaw_deg is None else f"{yaw_deg:g}°"
        lines.append(_line(f"stream    goto {north_m:g} {east_m:g} {down_m:g} yaw {yaw}", style="cyan"))
    return lines


def link_lines(state: GcsState, now_s: float) -> list[Text]:
    """Heartbeat age, rates, loss, bad frames, lost/recovered counts, busiest messages."""
    link = state.link
    age_s = linkstats.heartbeat_age_s(link, now_s)
    age = "never" if age_s is None else f"{age_s:.1f} s ago"
    lines = [
        _line(f"heartbeat {age}, {link.heartbeats} received (lost after {HEARTBEAT_TIMEOUT_S} s)"),
        _line(f"rate      {linkstats.total_rate_hz(link):.0f} msg/s, {link.bytes_per_s / 1000:.1f} kB/s, "
             f"{link.messages} messages"),
        _line(f"seq loss  {link.seq_lost} ({linkstats.loss_percent(link):.2f}%) · bad frames {link.bad_frames}"
             f" · others {link.other_messages}"),
        _line(f"lost      {link.lost_events} times, recovered {link.recoveries}"),
        *(_line(text, style="bold red" if "dropped" in text and link.unsigned_dropped + link.bad_signature_dropped
                else "") for text in signing_texts(state)),
    ]
    busiest = sorted(link.rates_hz.items(), key=lambda item: -item[1])[:TOP_RATES]
    if busiest:
        lines.append(_line(" ".join(f"{name} {rate:.0f}" for name, rate in busiest), style="dim"))
    return lines


def signing_texts(state: GcsState) -> list[str]:
    """The vehicle's drops (SYS_STATUS.errors_comm) and, when we sign, our signature check's counts."""
    link = state.link
    vehicle = "?" if link.vehicle_dropped is None else str(link.vehicle_dropped)
    if not state.signing:
        return [f"signing   off · vehicle dropped {vehicle} frames"]
    return [f"signing   on · {link.signed} signed · vehicle dropped {vehicle}",
            f"dropped   {link.unsigned_dropped} unsigned, {link.bad_signature_dropped} bad/replayed/stale"]


def commands_lines(state: GcsState, now_s: float, limit: int) -> list[Text]:
    """The last commands sent and what the vehicle answered (COMMAND_ACK result or parameter echo)."""
    records = state.commands[-limit:]
    if not records:
        return [_line("none sent yet", style="dim")]
    lines = []
    for record in records:
        if record.pending:
            result = Text(f"waiting (attempt {record.attempts}) {record.detail}", style="yellow")
        else:
            result = Text(f"{record.result} {record.detail}".strip(),
                          style="green" if record.result == ACCEPTED else "bold red")
        lines.append(_line(f"{now_s - record.sent_s:6.1f} s ago  ", (f"{record.label:<22}", "bold"), result))
    return lines
