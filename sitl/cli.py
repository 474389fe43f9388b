"""sitl-quad: the paper's quadrotor as a MAVLink 2 SITL vehicle (PX4 SITL on the wire).

    sitl-quad                      # UDP to 127.0.0.1:14550 (ground station) and :14540 (API)
    sitl-quad --udp 14550 --tcp 5760 --speed 2
    sitl-quad --paper 4.1          # Section 4.1 live: armed, reference (0.8, 0.8, 0.8) m z-up
    sitl-quad --lockstep --seed 3  # advance on 'step N' lines from stdin (deterministic)
"""

from __future__ import annotations

import argparse
import logging
import os
import sys

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from sitl import params, scenarios  # noqa: E402

log = logging.getLogger("sitl-quad")

SPEED_RANGE = (0.01, 1000.0)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):
        """One line naming the flag, exit code 2 (argparse would print the usage first)."""
        self.exit(2, f"{self.prog}: error: {message}\n")


def _udp(text: str) -> tuple[int, int]:
    try:
        parts = [int(x) for x in text.split(":")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--udp takes PORT or PORT:LOCAL_PORT, got {text!r}") from None
    if len(parts) not in (1, 2) or not all(0 < x < 65536 for x in parts):
        raise argparse.ArgumentTypeError(f"--udp ports must be within [1, 65535], got {text!r}")
    return parts[0], parts[1] if len(parts) == 2 else 0


def _port(text: str) -> int:
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--tcp takes a port number, got {text!r}") from None
    if not 0 < port < 65536:
        raise argparse.ArgumentTypeError(f"--tcp port must be within [1, 65535], got {port}")
    return port


def _ranged(flag: str, low: float, high: float, kind=float):
    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{flag} takes a number, got {text!r}") from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"{flag} must be within [{low:g}, {high:g}], got {text}")
        return value

    return parse


def _param(text: str) -> tuple[str, float | str]:
    name, sep, value = text.partition("=")
    if not sep or not name or not value:
        raise argparse.ArgumentTypeError(f"--param takes NAME=VALUE, got {text!r}")
    try:
        return name, float(value)
    except ValueError:
        return name, value  # a choice name ("fixed"); checked with the other overrides


def build_parser() -> argparse.ArgumentParser:
    dt = params.BY_SYMBOL["dt"]
    parser = _Parser(prog="sitl-quad", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--udp", type=_udp, action="append", metavar="PORT[:LOCAL]",
                        help="send to TARGET_HOST:PORT from LOCAL (default: any free port); repeatable")
    parser.add_argument("--tcp", type=_port, action="append", metavar="PORT",
                        help="serve TCP clients on PORT (ArduPilot style, e.g. 5760); repeatable")
    parser.add_argument("--target-host", default="127.0.0.1", help="host of the --udp ports")
    parser.add_argument("--instance", type=_ranged("--instance", 0, 254, int), default=0,
                        help="instance N: system id N + 1, every port + N")
    parser.add_argument("--autopilot", choices=("px4", "generic"), default="px4")
    parser.add_argument("--dt", type=_ranged("--dt", dt.low, dt.high), default=dt.value,
                        help=f"control period T in s (default {dt.value:g}: {1 / dt.value:g} Hz)")
    parser.add_argument("--speed", type=_ranged("--speed", *SPEED_RANGE), default=1.0,
                        help="simulated seconds per wall-clock second")
    parser.add_argument("--lockstep", action="store_true",
                        help="advance only on 'step N' lines from stdin; prints 'stepped K t=S'")
    parser.add_argument("--seed", type=_ranged("--seed", 0, 2 ** 32 - 1, int), default=0)
    parser.add_argument("--home", default="47.397742,8.545594,488.0", metavar="LAT,LON,ALT",
                        help="home position: origin of local NED (deg, deg, m AMSL)")
    parser.add_argument("--paper", choices=("4.1", "4.2"), help="start the paper's experiment live")
    parser.add_argument("--config", help="TOML file of parameter overrides (see docs/params.md)")
    parser.add_argument("--param", type=_param, action="append", metavar="NAME=VALUE",
                        help="set a parameter at start; repeatable")
    parser.add_argument("--log-level", choices=("debug", "info", "warning", "error"), default="info")
    return parser


def _parameters(args) -> dict[str, float]:
    """The parameters at start; ValueError names the flag (and the parameter and its range)."""
    p = params.with_overrides(params.defaults(), {"dt": args.dt, "ground": 1})
    if args.config:
        try:
            p = params.with_overrides(p, params.load_overrides(args.config))
        except (ValueError, OSError) as exc:
            raise ValueError(f"--config {args.config}: {exc}") from None
    if args.param:
        try:
            p = params.with_overrides(p, dict(args.param))
        except ValueError as exc:
            raise ValueError(f"--param: {exc}") from None
    if args.paper:
        from sitl import batch

        p = batch.scenario_params(p, scenarios.SCENARIOS[args.paper])
    return p


def _resolve(host: str) -> None:
    """ValueError naming --target-host when the host has no IPv4 address."""
    import socket

    try:
        socket.getaddrinfo(host, None, socket.AF_INET, socket.SOCK_DGRAM)
    except OSError as exc:
        raise ValueError(f"--target-host: cannot resolve {host!r}: {exc.strerror or exc}") from None


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=args.log_level.upper(), stream=sys.stderr,
                        format="%(asctime)s %(name)s %(levelname)s: %(message)s")
    from sitl.mav.server import home_from_text

    try:
        home = home_from_text(args.home)
        p = _parameters(args)
        _resolve(args.target_host)
    except ValueError as exc:
        print(f"sitl-quad: error: {exc}", file=sys.stderr)
        return 2
    return _serve(args, p, home)


def _serve(args, p: dict[str, float], home) -> int:
    import numpy as np

    from sitl import realtime
    from sitl.mav import protocol
    from sitl.mav.handlers import Identity
    from sitl.mav.link import LinkError, open_link
    from sitl.mav.mavlink import mavlink
    from sitl.mav.server import Server
    from sitl.vehicle import Vehicle

    n = args.instance
    udp = args.udp or ([] if args.tcp else [(protocol.GCS_PORT, 0), (protocol.API_PORT, 0)])
    udp = [(remote + n, local + n if local else 0) for remote, local in udp]
    tcp = [port + n for port in (args.tcp or [])]
    sysid = protocol.VEHICLE_SYSID + n
    try:
        link = open_link(udp, args.target_host, tcp, sysid, protocol.VEHICLE_COMPID)
    except LinkError as exc:
        print(f"sitl-quad: error: {exc}", file=sys.stderr)
        return 2
    autopilot = mavlink.MAV_AUTOPILOT_PX4 if args.autopilot == "px4" else mavlink.MAV_AUTOPILOT_GENERIC
    vehicle = Vehicle(p, np.random.default_rng(args.seed), paper=args.paper)
    server = Server(vehicle, link, Identity(sysid, protocol.VEHICLE_COMPID, autopilot, home))
    log.info("system %d, component %d, %s, T = %g s, home %.7f,%.7f,%g", sysid, protocol.VEHICLE_COMPID,
             args.autopilot, p["dt"], home.lat0_deg, home.lon0_deg, home.alt0_m)
    for line in server.describe():
        print(line)
    print("ready", flush=True)
    try:
        if args.lockstep:
            realtime.run_lockstep(server, sys.stdin, sys.stdout, p["dt"])
        else:
            realtime.run_paced(server, realtime.WallClock(), p["dt"], args.speed, link.sockets)
    except KeyboardInterrupt:
        log.info("interrupted")
    finally:
        link.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
