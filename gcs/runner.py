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
from gcs.pilot import Pilot
from gcs.summary import build_summary, fleet_summary

log = logging.getLogger(__name__)

WAIT_S = 0.01
"""Longest wait between turns (s): well under the setpoint period."""
WAITING_REPORT_PERIOD_S = 5.0
"""How often the headless monitor repeats what it is waiting for while no vehicle has appeared."""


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
    """(system id, actions.Goto): each vehicle of a fleet flown to its own point (--fleet-goto)."""
    plot_path: str | None = None
    """--plot: keep every position pair and draw them into this PNG on exit (gcs.plot)."""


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
        if options.plot_path is not None:
            self.state.errors.history = estimation.PairHistory()
        """Every vehicle on the link, by system id (the fleet table, the summary's sections)."""
        self.focused_in_fleet = False
        """self.state is one of self.fleet's states (focused from the fleet table)."""
        self.fleet_pilots: dict[int, Pilot] = {}
        """--fleet-goto: one pilot per system id, started when that vehicle appears."""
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

    def focus(self, index: int) -> None:
        """Show and command the fleet table's row `index` (clamped); nothing with one vehicle."""
        ids = fleet.system_ids(self.fleet)
        if len(ids) < 2:
            self.ui = replace(self.ui, fleet_table=True, notice="one vehicle on the link: nothing to focus")
            return
        sysid = ids[min(max(index, 0), len(ids) - 1)]
        self.state = self.fleet.states[sysid]
        self.focused_in_fleet = True
        self.ui = replace(self.ui, fleet_table=False, selected=ids.index(sysid), notice=f"focused on system {sysid}")

    def step(self) -> None:
        before = events.mark(self.state)
        state, apply, view = self.state, model.apply, self.fleet
        separate = not self.focused_in_fleet
        shared = state if separate else None
        for time_s, msg in self.source.receive():
            if separate:
                apply(state, msg, time_s)
            fleet.apply(view, msg, time_s, getattr(msg, "gcs_source", None), shared)
        now_s = self.source.clock()
        if separate:
            model.tick(state, now_s)
        fleet.tick(view, now_s)
        if self.pilot:
            self._fly(now_s)
            self._fly_fleet(now_s)
        for line in events.events(before, self.state):
            log.info("%s", line)
        self.on_turn(self)

    def _fly(self, now_s: float) -> None:
        self.state, out = self.pilot.step(self.state, now_s)
        vehicle = self.state.vehicle
        for message in out:
            target = (vehicle.system_id, vehicle.component_id) if vehicle else (0, 0)
            self.source.send(message, *target)
        if self.pilot.notices:
            self.ui = replace(self.ui, notice=self.pilot.notices[-1])
            self.pilot.notices.clear()
        streaming = _stream_for_ui(self.pilot.stream)
        if streaming != self.ui.streaming:
            self.ui = replace(self.ui, streaming=streaming)

    def _fly_fleet(self, now_s: float) -> None:
        """--fleet-goto: each listed vehicle's own pilot, addressed to that vehicle only."""
        for sysid, goto in self.options.fleet_goto:
            state = self.fleet.states.get(sysid)
            if state is None or state.vehicle is None:
                continue
            pilot = self.fleet_pilots.get(sysid)
            if pilot is None:
                pilot = self.fleet_pilots[sysid] = Pilot(now_s)
                pilot.submit(state, goto, now_s)
                log.info("system %d: goto %g %g %g", sysid, goto.north_m, goto.east_m, goto.down_m)
            state, out = pilot.step(state, now_s)
            self.fleet.states[sysid] = state
            for message in out:
                self.source.send(message, sysid, state.vehicle.component_id)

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
        summary["fleet"] = fleet_summary(self.fleet, self.source.clock(),
                                         {s: p.setpoints_sent for s, p in self.fleet_pilots.items()})
        summary["fleet_conflicts"] = sorted(self.fleet.conflicts)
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

    from gcs.fleetview import render_fleet
    from gcs.terminal import cbreak, read_keys
    from gcs.view import render

    console = Console()
    period_s = 1.0 / monitor.options.refresh_hz
    next_draw_s = 0.0

    def draw():
        width, height = console.size
        if monitor.ui.fleet_table and len(monitor.fleet.states) > 1:
            return render_fleet(monitor.fleet, monitor.ui, monitor.source.clock(), width, height,
                                monitor.options.title)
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
