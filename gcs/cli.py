"""gcs-monitor: command line, start-up and shut-down around gcs.runner.

Every flag is checked before anything opens or is sent; a bad one gets argparse's standard error (the
usage line, then `gcs-monitor: error: argument --flag: ...` naming what is allowed) and exit status 2.
"""

import argparse
import logging
import os
import signal
import sys

from gcs import actions, missionfile
from gcs.link import DEFAULT_CONNECT
from gcs.runner import Monitor, RunOptions, run_headless, run_screen
from gcs.schedule import parse_schedule
from gcs.startup import open_session
from sitl.mav.protocol import signing_key_from_text

log = logging.getLogger("gcs")

URL_PREFIXES = ("udpin:", "udpout:", "udp:", "udpbcast:", "tcp:", "tcpin:", "/dev/", "COM")
MAX_DURATION_S = 1e6
MAX_LINKS = 64
"""Most links one monitor watches (--connect, repeated or as port ranges)."""
SEND_FLAGS = ("goto", "schedule", "fleet_goto", "mission", "param", "sitl", "forward", "tlog", "signing_key")


def _number(low: float, high: float, what: str, kind=float, low_open: bool = False):
    """An argparse type: a number of kind in [low, high] ((low, high] if low_open), described by what."""
    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if not ((low < value if low_open else low <= value) and value <= high):
            raise argparse.ArgumentTypeError(f"must be {what}, got {text}")
        return value
    return parse


def _url(text: str) -> str:
    """An argparse type: a pymavlink URL, with a port 1-65535 for udp and tcp ones."""
    if not text.startswith(URL_PREFIXES):
        raise argparse.ArgumentTypeError(f"expected a pymavlink URL (udpin:HOST:PORT, udpout:HOST:PORT, "
                                         f"tcp:HOST:PORT, tcpin:HOST:PORT or a serial device), got {text!r}")
    if text.startswith(("udp", "tcp")):
        host, _, port = text.split(":", 1)[1].rpartition(":")
        if not host or not port.isdigit() or not 1 <= int(port) <= 65535:
            raise argparse.ArgumentTypeError(f"expected HOST:PORT with PORT 1-65535 after the scheme, got {text!r}")
    return text


def _urls(text: str) -> list[str]:
    """An argparse type: one pymavlink URL, or a udp/tcp URL with a port range FIRST-LAST (one link
    per port, in order: udpin:0.0.0.0:14550-14553 is four links)."""
    head, _, ports = text.rpartition(":")
    first, dash, last = ports.partition("-")
    if not (dash and text.startswith(("udp", "tcp"))):
        return [_url(text)]
    if not (first.isdigit() and last.isdigit() and 1 <= int(first) <= int(last) <= 65535):
        raise argparse.ArgumentTypeError(f"expected a port range FIRST-LAST within 1-65535, FIRST <= LAST, "
                                         f"got {text!r}")
    if int(last) - int(first) >= MAX_LINKS:
        raise argparse.ArgumentTypeError(f"at most {MAX_LINKS} links, got {int(last) - int(first) + 1} in {text!r}")
    return [_url(f"{head}:{port}") for port in range(int(first), int(last) + 1)]


def _signing_key(text: str) -> bytes:
    """An argparse type: the 32-byte signing key of a hex string or a passphrase."""
    try:
        return signing_key_from_text(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def _build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="gcs-monitor",
        description="Terminal MAVLink ground station: flies the vehicle and shows its onboard estimate against "
        "the simulator's truth.",
        epilog="Keys on the screen: a arm, d disarm, t takeoff, l land, h hold, r return, g goto, "
        "p param, : command line, ? help, q quit; on the fleet table j/k select, n/b page, s sort, f filter, "
        "o mode filter, m map, Enter focus, Tab back. See docs/gcs.md.")
    p.add_argument("--connect", metavar="URL", type=_urls, action="append",
                   help=f"pymavlink URL of the vehicle link (default {DEFAULT_CONNECT}); repeatable, or a port "
                   "range such as udpin:0.0.0.0:14550-14553, to watch several links (MAVLink networks) at once")
    p.add_argument("--target-system", type=_number(0, 255, "an integer 0-255", kind=int), default=0, metavar="N",
                   help="system id of the vehicle to follow, 1-255 (default 0: the first vehicle heard)")
    p.add_argument("--goto", nargs="+", metavar="N E D [YAW]",
                   help="fly to local NED N E D (m) [yaw deg]: stream setpoints, switch to OFFBOARD, arm if needed")
    p.add_argument("--schedule", metavar="FILE", help="timed setpoints, lines 'T_S N E D [YAW_DEG]'")
    p.add_argument("--fleet-goto", metavar="FILE",
                   help="fly each vehicle of a fleet to its own point: lines 'SYSID N E D [YAW_DEG]', or "
                   "'LINK:SYSID N E D [YAW_DEG]' for a vehicle of the LINK-th --connect (from 0)")
    p.add_argument("--mission", metavar="FILE",
                   help="upload FILE (QGC .plan JSON or QGC WPL 110 text), arm, fly it in AUTO.MISSION and follow it")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help="set a parameter (repeatable)")
    p.add_argument("--duration", type=_number(0, MAX_DURATION_S, f"a number of seconds > 0 and <= {MAX_DURATION_S:g}",
                                              low_open=True), metavar="S", help="run headless for S seconds, then exit")
    p.add_argument("--summary-json", metavar="PATH", help="write error, link and command statistics (headless)")
    p.add_argument("--headless", action="store_true", help="no screen; log events to stderr")
    p.add_argument("--tlog", metavar="PATH", help="record every message to a telemetry log (.tlog)")
    p.add_argument("--plot", metavar="FILE.png",
                   help="on exit, draw the flight's position estimate against the truth, its error and NEES "
                   "into FILE.png (as gcs-plot; needs the plots extra)")
    p.add_argument("--replay", metavar="PATH", help="play a .tlog into the view instead of connecting")
    p.add_argument("--replay-speed", type=_number(0.01, 100, "a factor 0.01-100"), default=1.0, metavar="X",
                   help="replay speed factor on the screen, 0.01-100 (default 1; headless replays run flat out)")
    p.add_argument("--forward", action="append", type=_url, default=[], metavar="URL",
                   help="bridge the link both ways to URL, e.g. udpout:127.0.0.1:14551 (repeatable)")
    p.add_argument("--signing-key", metavar="KEY", type=_signing_key,
                   help="sign the link (MAVLink 2 signing; the vehicle must hold the same key): 64 hex digits, "
                   "or a passphrase hashed with SHA-256 as MAVProxy's 'signing setup PASSPHRASE'")
    p.add_argument("--refresh-hz", type=_number(1, 30, "a rate 1-30 Hz"), default=5.0, metavar="HZ",
                   help="screen refresh rate, 1-30 (default 5)")
    p.add_argument("--log", metavar="PATH", help="write the event log to PATH (on the screen it goes nowhere else)")
    p.add_argument("--sitl-command", metavar="CMD", help="command that starts the simulator (default: sitl-quad)")
    p.add_argument("--sitl", nargs=argparse.REMAINDER, metavar="ARGS",
                   help="start sitl-quad with ARGS (everything after --sitl) and connect to it; must come last")
    return p


def _actions(parser: argparse.ArgumentParser, args) -> tuple[list, list]:
    """(actions at start, schedule) from --param, --goto, --schedule; errors exit 2."""
    start: list = []
    try:
        start += [actions.param_from_assignment(text) for text in args.param]
    except actions.InputError as error:
        parser.error(f"argument --param: {error}")
    if args.goto is not None:
        try:
            start.append(actions.goto_from_words(args.goto))
        except actions.InputError as error:
            parser.error(f"argument --goto: {error}")
    schedule: list = []
    if args.schedule:
        if args.goto is not None:
            parser.error("argument --schedule: cannot be combined with --goto (put the goto in the schedule at time 0)")
        try:
            with open(args.schedule, encoding="utf-8") as schedule_file:
                schedule = parse_schedule(schedule_file.read(), args.schedule)
        except OSError as error:
            parser.error(f"argument --schedule: cannot read {args.schedule}: {error.strerror}")
        except actions.InputError as error:
            parser.error(f"argument --schedule: {error}")
    if args.mission:
        if args.goto is not None or args.schedule:
            parser.error("argument --mission: cannot be combined with --goto or --schedule")
        try:
            with open(args.mission, encoding="utf-8") as mission_file:
                start.append(actions.FlyMission(missionfile.parse_mission(mission_file.read(), args.mission)))
        except OSError as error:
            parser.error(f"argument --mission: cannot read {args.mission}: {error.strerror}")
        except (UnicodeDecodeError, actions.InputError) as error:
            parser.error(f"argument --mission: {error}")
    return start, schedule


def _fleet_goto(parser: argparse.ArgumentParser, args) -> list:
    if not args.fleet_goto:
        return []
    try:
        with open(args.fleet_goto, encoding="utf-8") as goto_file:
            return actions.parse_fleet_goto(goto_file.read(), args.fleet_goto)
    except OSError as error:
        parser.error(f"argument --fleet-goto: cannot read {args.fleet_goto}: {error.strerror}")
    except actions.InputError as error:
        parser.error(f"argument --fleet-goto: {error}")


def parse_args(argv: list[str] | None = None):
    """Checked arguments plus derived .start_actions, .schedule_entries, .headless."""
    parser = _build_parser()
    args = parser.parse_args(argv)
    if args.connect is not None:
        args.connect = [url for urls in args.connect for url in urls]
        if len(args.connect) > MAX_LINKS:
            parser.error(f"argument --connect: at most {MAX_LINKS} links, got {len(args.connect)}")
        if len(set(args.connect)) < len(args.connect):
            parser.error("argument --connect: a URL given twice")
        if len(args.connect) > 1 and args.forward:
            parser.error("argument --forward: bridges one link; it cannot be combined with several --connect")
        if len(args.connect) > 1 and args.sitl is not None:
            parser.error("argument --sitl: starts one simulator on one link; give one --connect at most")
    if args.replay:
        used = [f"--{name.replace('_', '-')}" for name in SEND_FLAGS if getattr(args, name) not in (None, [], False)]
        if args.connect is not None:
            used.insert(0, "--connect")
        if used:
            parser.error("argument --replay: plays a log and sends nothing; it cannot be combined with "
                         + ", ".join(used))
        if not os.path.isfile(args.replay):
            parser.error(f"argument --replay: no such file {args.replay!r}")
    if args.plot is not None:
        if not args.plot.lower().endswith(".png"):
            parser.error(f"argument --plot: must name a .png file, got {args.plot!r}")
        from gcs.plot import missing_plot_modules
        missing = missing_plot_modules()
        if missing:
            parser.error(f"argument --plot: {missing}")
    args.start_actions, args.schedule_entries = _actions(parser, args)
    args.fleet_goto_entries = _fleet_goto(parser, args)
    links = len(args.connect) if args.connect else 1
    for (link, sysid), _ in args.fleet_goto_entries:
        if link >= links:
            parser.error(f"argument --fleet-goto: vehicle {link}:{sysid} is on link {link}, "
                         f"but there {'is' if links == 1 else 'are'} {links} link{'s' * (links > 1)} (0-{links - 1})")
    args.headless = args.headless or args.duration is not None or args.summary_json is not None
    return args


def _configure_logging(args) -> None:
    root = logging.getLogger()
    root.setLevel(logging.INFO)
    formatter = logging.Formatter("%(asctime)s gcs-monitor %(levelname)s %(message)s")
    if args.log:
        handler = logging.FileHandler(args.log)
        handler.setFormatter(formatter)
        root.addHandler(handler)
    if args.headless:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(formatter)
        root.addHandler(handler)
    if not root.handlers:
        root.addHandler(logging.NullHandler())


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    no_terminal = not args.headless and not sys.stdout.isatty()
    args.headless = args.headless or no_terminal
    _configure_logging(args)
    if no_terminal:
        log.warning("stdout is not a terminal: running headless")
    try:
        with open_session(args) as session:
            options = RunOptions(title=session.title, connect=session.connect, headless=args.headless,
                                 duration_s=args.duration, summary_path=args.summary_json,
                                 refresh_hz=args.refresh_hz, target_system=args.target_system,
                                 actions=args.start_actions, schedule=args.schedule_entries,
                                 replay=bool(args.replay), fleet_goto=args.fleet_goto_entries,
                                 plot_path=args.plot, links=session.links)
            monitor = Monitor(session.source, options, on_turn=session.on_turn)
            for signum in (signal.SIGINT, signal.SIGTERM):
                signal.signal(signum, monitor.stop)
            return run_headless(monitor) if args.headless else run_screen(monitor)
    except KeyboardInterrupt:
        return 130
