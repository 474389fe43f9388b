"""The monitor's loop: source -> model -> pilot -> link, and the screen or the headless log.

One thread. Each turn: take the messages that arrived, apply them, advance time, let the pilot send,
read keys, redraw when due, then wait on the sockets and stdin for at most WAIT_S.
"""

from dataclasses import dataclass, field, replace
import json
import logging
import math
import select
import sys

from gcs import actions, commandlog, estimation, events, fleet, keys, model
from gcs.keys import UiState
from gcs.mav import mavlink
from gcs.outgoing import CommandLong, GcsHeartbeat
from gcs.pilot import HEARTBEAT_PERIOD_S, Pilot
from gcs.summary import build_summary, fleet_summary

log = logging.getLogger(__name__)

WAIT_S = 0.01
"""Longest wait between turns (s): well under the setpoint period."""
WAITING_REPORT_PERIOD_S = 5.0
"""How often the headless monitor repeats what it is waiting for while no vehicle has appeared."""
HOME_SWEEP_PERIOD_S = 1.0
"""How often the fleet's vehicles without a HOME_POSITION are asked for one (the truth position needs it;
the fleet stream profile does not stream it)."""
HOME_REQUESTS_PER_SWEEP = 250
"""At most this many HOME_POSITION requests per sweep (a 1000-vehicle fleet is asked in 4 s)."""
HOME_REQUEST_PERIOD_S = 5.0
"""One vehicle is asked again after this long (s) if it has not answered."""


@dataclass
class RunOptions:
    """What cli.py decided. actions: done at start (params, goto); schedule: timed gotos."""

    title: str
    connect: str
    headless: bool = False
    duration_s: float | None = None
    summary_path: str | None = None
    refresh_hz: float = 5.0
    target_system: int = 0
    actions: list = field(default_factory=list)
    schedule: list = field(default_factory=list)
    replay: bool = False
    fleet_goto: list = field(default_factory=list)
    """((link, system id), actions.Goto): each vehicle of a fleet flown to its own point (--fleet-goto)."""
    plot_path: str | None = None
    """--plot: keep every position pair and draw them into this PNG on exit (gcs.plot)."""
    links: list = field(default_factory=list)
    """The URL of each link, in order (one link if empty: `connect`)."""


def _stream_for_ui(stream) -> tuple | None:
    """(north m, east m, down m, yaw deg or None) of the setpoint being streamed, or None."""
    if stream is None:
        return None
    yaw_deg = None if math.isnan(stream.yaw_rad) else round(math.degrees(stream.yaw_rad), 3)
    return (stream.north_m, stream.east_m, stream.down_m, yaw_deg)


class Monitor:
    """Holds the state of one run; step() is one turn of the loop.

    stop() (from a signal handler, say) ends the run after the current turn, so every message that
    was received has been applied before the summary is written.
    """

    def __init__(self, source, options: RunOptions, on_turn=None):
        self.source = source
        self.options = options
        started_s = source.clock()
        self.state = model.GcsState(started_s=started_s, target_system=options.target_system,
                                    signing=bool(getattr(source, "signing", False)))
        self.fleet = fleet.FleetView(started_s, history=options.plot_path is not None)
        """Every vehicle on every link, by (link, system id) (the fleet table, the summary's sections)."""
        if options.plot_path is not None:
            self.state.errors.history = estimation.PairHistory()
        self.focused_in_fleet = False
        """self.state is one of self.fleet's states (focused from the fleet table)."""
        self.link_index = 0
        """The link of the vehicle self.state follows: the operator's commands go out on it only."""
        self.fleet_pilots: dict[fleet.VehicleKey, Pilot] = {}
        """--fleet-goto: one pilot per (link, system id), started when that vehicle appears."""
        self.links = len(options.links) or 1
        self._next_heartbeat_s = started_s
        self._next_home_sweep_s = started_s
        self._home_asked_s: dict[fleet.VehicleKey, float] = {}
        self.pilot = Pilot(started_s) if source.can_send else None
        self.ui = UiState(fleet_table=options.target_system == 0)
        self.quit = False
        self.stop_requested = False
        self.on_turn = on_turn or (lambda monitor: None)
        if self.pilot:
            self.pilot.load_schedule(options.schedule)
            for action in options.actions:
                self.submit(action)

    def submit(self, action: actions.Action) -> None:
        if isinstance(action, actions.Quit):
            self.quit = True
            return
        if isinstance(action, actions.Focus):
            self.focus(action.index)
            return
        if isinstance(action, actions.NextModeFilter):
            self._next_mode_filter()
            return
        if self.pilot is None:
            self.ui = replace(self.ui, notice="replay: commands are not sent")
            return
        try:
            self.pilot.submit(self.state, action, self.source.clock())
        except actions.InputError as error:
            self.ui = replace(self.ui, notice=f"not sent: {error}")
            log.warning("not sent: %s", error)

    def on_key(self, key: str) -> None:
        self.ui, action = keys.on_key(self.ui, key)
        if action is not None:
            self.submit(action)

    def table(self) -> list[fleet.Row]:
        """The fleet table's rows as the screen shows them (sorted and filtered as the keys chose)."""
        ui = self.ui
        return fleet.table(self.fleet, self.source.clock(), ui.sort, ui.filter, ui.mode_filter)

    def focus(self, index: int) -> None:
        """Show and command the fleet table's row `index` (clamped); nothing with one vehicle."""
        if len(self.fleet.states) < 2:
            self.ui = replace(self.ui, fleet_table=True, notice="one vehicle on the link: nothing to focus")
            return
        shown = self.table()
        if not shown:
            self.ui = replace(self.ui, fleet_table=True, notice="no vehicle passes the filter: nothing to focus")
            return
        index = min(max(index, 0), len(shown) - 1)
        link, sysid = key = shown[index].key
        self.state = self.fleet.states[key]
        self.focused_in_fleet = True
        self.link_index = link
        where = f" on link {link}" if self.links > 1 else ""
        self.ui = replace(self.ui, fleet_table=False, selected=index, notice=f"focused on system {sysid}{where}")

    def focused_key(self) -> fleet.VehicleKey | None:
        """(link, system id) of the vehicle the monitor follows, None before one is heard."""
        vehicle = self.state.vehicle
        return None if vehicle is None else (self.link_index, vehicle.system_id)

    def _next_mode_filter(self) -> None:
        """The fleet table: only the next mode the fleet is in (by name), after the last one all again."""
        choices = [""] + fleet.modes(self.fleet)
        at = choices.index(self.ui.mode_filter) if self.ui.mode_filter in choices else 0
        mode = choices[(at + 1) % len(choices)]
        self.ui = replace(self.ui, mode_filter=mode, selected=0,
                          notice=f"mode filter: {mode}" if mode else "mode filter off")

    def step(self) -> None:
        before = events.mark(self.state)
        state, apply, view = self.state, model.apply, self.fleet
        separate = not self.focused_in_fleet
        shared = state if separate else None
        followed, several = self.link_index, self.links > 1
        for time_s, msg in self.source.receive():
            link = msg.gcs_link if several else 0
            if link != followed:
                fleet.apply(view, msg, time_s, getattr(msg, "gcs_source", None), None, link)
                continue
            if separate:
                apply(state, msg, time_s)
            fleet.apply(view, msg, time_s, getattr(msg, "gcs_source", None), shared, link)
        now_s = self.source.clock()
        if separate:
            model.tick(state, now_s)
        fleet.tick(view, now_s)
        if self.pilot:
            self._fly(now_s)
            self._fly_fleet(now_s)
            self._heartbeat_other_links(now_s)
            self._ask_homes(now_s)
        for line in events.events(before, self.state):
            log.info("%s", line)
        self.on_turn(self)

    def _fly(self, now_s: float) -> None:
        self.state, out = self.pilot.step(self.state, now_s)
        vehicle = self.state.vehicle
        for message in out:
            target = (vehicle.system_id, vehicle.component_id) if vehicle else (0, 0)
            self.source.send(message, *target, link=self.link_index)
        if self.pilot.notices:
            self.ui = replace(self.ui, notice=self.pilot.notices[-1])
            self.pilot.notices.clear()
        streaming = _stream_for_ui(self.pilot.stream)
        if streaming != self.ui.streaming:
            self.ui = replace(self.ui, streaming=streaming)

    def _fly_fleet(self, now_s: float) -> None:
        """--fleet-goto: each listed vehicle's own pilot, addressed to that vehicle only."""
        for key, goto in self.options.fleet_goto:
            state = self.fleet.states.get(key)
            if state is None or state.vehicle is None:
                continue
            link, sysid = key
            pilot = self.fleet_pilots.get(key)
            if pilot is None:
                pilot = self.fleet_pilots[key] = Pilot(now_s)
                pilot.submit(state, goto, now_s)
                where = f" on link {link}" if self.links > 1 else ""
                log.info("system %d%s: goto %g %g %g", sysid, where, goto.north_m, goto.east_m, goto.down_m)
            state, out = pilot.step(state, now_s)
            self.fleet.states[key] = state
            for message in out:
                self.source.send(message, sysid, state.vehicle.component_id, link=link)

    def _heartbeat_other_links(self, now_s: float) -> None:
        """Each link its own ground-station HEARTBEAT at 1 Hz (the pilot's goes out on the followed link)."""
        if self.links < 2 or now_s < self._next_heartbeat_s:
            return
        self._next_heartbeat_s = now_s + HEARTBEAT_PERIOD_S
        for link in range(self.links):
            if link != self.link_index:
                self.source.send(GcsHeartbeat(), 0, 0, link=link)

    def _ask_homes(self, now_s: float) -> None:
        """Ask the fleet's vehicles without a HOME_POSITION for one (REQUEST_MESSAGE), a few per sweep;
        the followed vehicle's pilot asks for its own."""
        if now_s < self._next_home_sweep_s or len(self.fleet.states) < 2:
            return
        self._next_home_sweep_s = now_s + HOME_SWEEP_PERIOD_S
        asked, budget = self._home_asked_s, HOME_REQUESTS_PER_SWEEP
        request = CommandLong(mavlink.MAV_CMD_REQUEST_MESSAGE, (mavlink.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0))
        for key, state in self.fleet.states.items():
            if state.home is not None or state.vehicle is None or state is self.state \
                    or now_s < asked.get(key, -math.inf) + HOME_REQUEST_PERIOD_S:
                continue
            asked[key] = now_s
            self.source.send(request, key[1], state.vehicle.component_id, link=key[0])
            budget -= 1
            if not budget:
                break

    def elapsed_s(self) -> float:
        return self.source.clock() - self.state.started_s

    def stop(self, *_signal_args) -> None:
        self.stop_requested = True

    def done(self) -> bool:
        if self.quit or self.stop_requested:
            return True
        if self.options.duration_s is not None and self.elapsed_s() >= self.options.duration_s:
            return True
        return self.options.replay and self.source.finished and self.options.headless

    def wait(self, extra_fds: list[int]) -> None:
        """Until a socket or stdin is readable, at most WAIT_S (not at all for a headless replay)."""
        if not (self.options.replay and self.options.headless):
            select.select(self.source.fds() + extra_fds, [], [], WAIT_S)

    def summary(self) -> dict:
        setpoints = self.pilot.setpoints_sent if self.pilot else 0
        summary = build_summary(self.state, self.source.clock(), setpoints, self.options.connect)
        summary["links"] = self.options.links or [self.options.connect]
        summary["fleet"] = fleet_summary(self.fleet, self.source.clock(),
                                         {k: p.setpoints_sent for k, p in self.fleet_pilots.items()}, summary["links"])
        summary["fleet_conflicts"] = [sysid for _, sysid in sorted(self.fleet.conflicts)] if self.links == 1 else \
            [list(key) for key in sorted(self.fleet.conflicts)]
        return summary

    def exit_code(self) -> int:
        """0: a vehicle was seen and every command was accepted (--fleet-goto: of every listed vehicle,
        each seen); 1 otherwise."""
        if self.state.vehicle is None:
            return 1
        states = [self.state] + [self.fleet.states.get(s) for s, _ in self.options.fleet_goto]
        if any(s is None for s in states):
            return 1
        failed = [r for s in states for r in s.commands if r.result not in (commandlog.ACCEPTED, None)]
        return 1 if failed else 0


def write_summary(monitor: Monitor, path: str) -> None:
    with open(path, "w", encoding="utf-8") as out:
        json.dump(monitor.summary(), out, indent=2, allow_nan=False)
        out.write("\n")
    log.info("summary written to %s", path)


def write_plot(monitor: Monitor, path: str) -> None:
    """gcs-plot's figure of this run (every vehicle's pairs since the monitor started; the vehicle
    of --target-system, else the only one, else the fleet's distribution). A failure is logged: the
    flight's summary and exit status stand."""
    from gcs import plot, plotdata

    flight = plotdata.flight_from_fleet(monitor.fleet, monitor.state.started_s,
                                        f"gcs-monitor {monitor.options.connect}")
    if not flight.tracks:
        log.warning("--plot: no estimate was paired with a truth; %s not written", path)
        return
    try:
        plot.write_png(plot.figure_for(flight, monitor.options.target_system or None), path)
    except (plotdata.PlotDataError, OSError) as error:
        log.warning("--plot: %s not written: %s", path, getattr(error, "strerror", None) or error)
        return
    log.info("plot written to %s", path)


def _finish(monitor: Monitor) -> None:
    if monitor.options.summary_path:
        write_summary(monitor, monitor.options.summary_path)
    if monitor.options.plot_path:
        write_plot(monitor, monitor.options.plot_path)


def run_headless(monitor: Monitor) -> int:
    """Run without a screen until the duration is over (or the replay ends, or a signal)."""
    next_report_s = monitor.source.clock()
    while not monitor.done():
        monitor.step()
        now_s = monitor.source.clock()
        if monitor.state.vehicle is None and now_s >= next_report_s and not monitor.options.replay:
            link = monitor.state.link
            log.info("waiting for a vehicle HEARTBEAT on %s (%d bad frames, %d messages from non-vehicles so far)",
                     monitor.options.connect, link.bad_frames, link.other_messages)
            next_report_s = now_s + WAITING_REPORT_PERIOD_S
        monitor.wait([])
    if monitor.stop_requested:
        log.info("stopped by a signal")
    _finish(monitor)
    if monitor.state.vehicle is None:
        log.warning("no vehicle heartbeat in %.1f s on %s", monitor.elapsed_s(), monitor.options.connect)
    return monitor.exit_code()


def run_screen(monitor: Monitor) -> int:
    """The full-screen view, with keys from stdin, until q or Ctrl-C."""
    from rich.console import Console
    from rich.live import Live

    from gcs.fleetview import per_page, render_fleet
    from gcs.terminal import cbreak, read_keys
    from gcs.view import render

    console = Console()
    period_s = 1.0 / monitor.options.refresh_hz
    next_draw_s = 0.0

    def draw():
        width, height = console.size
        if monitor.ui.fleet_table and len(monitor.fleet.states) > 1:
            if monitor.ui.page_rows != per_page(height):
                monitor.ui = replace(monitor.ui, page_rows=per_page(height))
            return render_fleet(monitor.fleet, monitor.ui, monitor.source.clock(), width, height,
                                monitor.options.title, monitor.focused_key())
        return render(monitor.state, monitor.ui, monitor.source.clock(), width, height,
                      monitor.options.title, replay=monitor.options.replay)

    with cbreak() as interactive, Live(draw(), console=console, screen=True, auto_refresh=False,
                                       redirect_stderr=False, redirect_stdout=False) as live:
        stdin_fds = [sys.stdin.fileno()] if interactive else []
        while not monitor.done():
            monitor.step()
            for fd in list(stdin_fds):
                pressed = read_keys(fd)
                if pressed is None:
                    stdin_fds.remove(fd)
                    continue
                for key in pressed:
                    monitor.on_key(key)
                    next_draw_s = 0.0
            now_s = monitor.source.clock()
            if now_s >= next_draw_s:
                live.update(draw(), refresh=True)
                next_draw_s = now_s + period_s
            monitor.wait(stdin_fds)
    _finish(monitor)
    return 0
