"""sitl-quad: the paper's quadrotor as a MAVLink 2 SITL vehicle (PX4 SITL on the wire).

    sitl-quad                      # UDP to 127.0.0.1:14550 (ground station) and :14540 (API)
    sitl-quad --udp 14550 --tcp 5760 --speed 2
    sitl-quad --paper 4.1          # Section 4.1 live: armed, reference (0.8, 0.8, 0.8) m z-up
    sitl-quad --lockstep --seed 3  # advance on 'step N' lines from stdin (deterministic)
    sitl-quad --count 100 --api-port-base 15000 --streams fleet   # a fleet (docs/fleet.md)
    sitl-quad --count 1000 --streams fleet    # 4 networks of 254: ground-station ports 14550..14553
"""

from __future__ import annotations

import argparse
import logging
import os
import sys

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from sitl import params, scenarios  # noqa: E402
from sitl.mav import protocol  # noqa: E402  (constants only)

log = logging.getLogger("sitl-quad")

SPEED_RANGE = (0.01, 1000.0)
DEFAULT_LOG_DIR = "log"
"""--log-dir's default, relative to the working directory: PX4 SITL's ./log/."""
LOG_DIR_ENV = "SITL_QUAD_LOG_DIR"
"""An environment variable that replaces that default (the test harnesses set it to none, so that
no test writes into the tree)."""
INSTANCE_RANGE = (0, 254 - protocol.VEHICLE_SYSID)
"""System id = VEHICLE_SYSID + instance stays within [1, 254]: 0 is broadcast, 255 the ground station's."""
PORT_MAX = 65535
COUNT_RANGE = (1, 10_000)
SYSID_RANGE = (1, 254)
"""MAVLink system ids of vehicles: 0 is broadcast, 255 the ground station's."""
SPACING_RANGE = (0.0, 1000.0)
NETWORK_SIZE_RANGE = (1, 254)
"""Vehicles per MAVLink network of a fleet: one network is one id space (system ids 1-254)."""


def _udp(text: str) -> list[tuple[int, int]]:
    """PORT or PORT:LOCAL_PORT, or a comma-separated list of them (a fleet's networks, in order)."""
    out = []
    for item in text.split(","):
        try:
            parts = [int(x) for x in item.split(":")]
        except ValueError:
            raise argparse.ArgumentTypeError(f"takes PORT or PORT:LOCAL_PORT (or a list: P1,P2,...), "
                                             f"got {text!r}") from None
        if len(parts) not in (1, 2) or not all(0 < x <= PORT_MAX for x in parts):
            raise argparse.ArgumentTypeError(f"ports must be within [1, {PORT_MAX}], got {text!r}")
        out.append((parts[0], parts[1] if len(parts) == 2 else 0))
    return out


def _port(text: str) -> int:
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"takes a port number, got {text!r}") from None
    if not 0 < port <= PORT_MAX:
        raise argparse.ArgumentTypeError(f"port must be within [1, {PORT_MAX}], got {port}")
    return port


def _ranged(low: float, high: float, kind=float):
    """An argparse type: a number within [low, high] (argparse names the flag)."""
    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"takes a number, got {text!r}") from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"must be within [{low:g}, {high:g}], got {text}")
        return value

    return parse


def _param(text: str) -> tuple[str, float | str]:
    name, sep, value = text.partition("=")
    if not sep or not name or not value:
        raise argparse.ArgumentTypeError(f"takes NAME=VALUE, got {text!r}")
    try:
        return name, float(value)
    except ValueError:
        return name, value  # a choice name ("fixed"); checked with the other overrides


def build_parser() -> argparse.ArgumentParser:
    dt = params.BY_SYMBOL["dt"]
    parser = argparse.ArgumentParser(prog="sitl-quad", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--udp", type=_udp, action="extend", metavar="PORT[:LOCAL][,...]",
                        help="send to TARGET_HOST:PORT from LOCAL (default: any free port); repeatable, or a "
                             "comma list; a fleet of several networks: network k on PORT + k, or the k-th of the list")
    parser.add_argument("--tcp", type=_port, action="append", metavar="PORT",
                        help="serve TCP clients on PORT (ArduPilot style, e.g. 5760); repeatable")
    parser.add_argument("--target-host", default="127.0.0.1", help="host of the --udp ports")
    parser.add_argument("--instance", type=_ranged(*INSTANCE_RANGE, int), default=0,
                        help=f"instance N in [{INSTANCE_RANGE[0]}, {INSTANCE_RANGE[1]}]: system id N + "
                             f"{protocol.VEHICLE_SYSID}, every port + N")
    parser.add_argument("--count", type=_ranged(*COUNT_RANGE, int), default=None,
                        help=f"run N vehicles in this process, N in [{COUNT_RANGE[0]}, {COUNT_RANGE[1]}] "
                             "(one batched step per period; docs/fleet.md); default 1, or --fleet's count")
    parser.add_argument("--fleet", metavar="FILE",
                        help="TOML file of a fleet's homes, one [[vehicle]] table with home = \"LAT,LON,ALT\" each "
                             "(instead of the --spacing grid)")
    parser.add_argument("--sysid", type=_ranged(*SYSID_RANGE, int), default=None,
                        help=f"system id of the first vehicle, in [{SYSID_RANGE[0]}, {SYSID_RANGE[1]}] "
                             f"(default {protocol.VEHICLE_SYSID} + --instance); vehicle i has --sysid + "
                             "i mod --network-size")
    parser.add_argument("--network-size", type=_ranged(*NETWORK_SIZE_RANGE, int), default=NETWORK_SIZE_RANGE[1],
                        metavar="S",
                        help=f"a fleet's vehicles per MAVLink network, S in [{NETWORK_SIZE_RANGE[0]}, "
                             f"{NETWORK_SIZE_RANGE[1]}] (default {NETWORK_SIZE_RANGE[1]}): vehicle i is in network "
                             "i // S with system id --sysid + i mod S, each network on its own ground-station port")
    parser.add_argument("--verbose", action="store_true",
                        help="a fleet's start-up listing names every vehicle's API link, not only the networks")
    parser.add_argument("--spacing", type=_ranged(*SPACING_RANGE), default=5.0, metavar="M",
                        help="a fleet's homes: a square grid this many metres apart, north and east of --home")
    parser.add_argument("--api-port-base", type=_port, default=None, metavar="PORT",
                        help=f"a fleet's vehicle i sends its API traffic to PORT + i "
                             f"(default {protocol.API_PORT} + --instance)")
    parser.add_argument("--streams", choices=tuple(protocol.STREAM_PROFILES), default="default",
                        help="stream rates at start: today's full set, or the lean fleet profile")
    parser.add_argument("--autopilot", choices=("px4", "generic"), default="px4")
    parser.add_argument("--dt", type=_ranged(dt.low, dt.high), default=dt.value,
                        help=f"control period T in s (default {dt.value:g}: {1 / dt.value:g} Hz)")
    parser.add_argument("--speed", type=_ranged(*SPEED_RANGE), default=1.0,
                        help="simulated seconds per wall-clock second")
    parser.add_argument("--lockstep", action="store_true",
                        help="advance only on 'step N' lines from stdin; prints 'stepped K t=S'")
    parser.add_argument("--seed", type=_ranged(0, 2 ** 32 - 1, int), default=0)
    parser.add_argument("--home", default="47.397742,8.545594,488.0", metavar="LAT,LON,ALT",
                        help="home position: origin of local NED (deg, deg, m AMSL)")
    parser.add_argument("--paper", choices=("4.1", "4.2"), help="start the paper's experiment live")
    parser.add_argument("--config", help="TOML file of parameter overrides (see docs/params.md)")
    parser.add_argument("--param", type=_param, action="append", metavar="NAME=VALUE",
                        help="set a parameter at start; repeatable")
    parser.add_argument("--signing-key", metavar="KEY",
                        help="sign the link (MAVLink 2 signing): 64 hex digits, or a passphrase hashed "
                             "with SHA-256 as MAVProxy's 'signing setup PASSPHRASE' does")
    parser.add_argument("--signing-setup", choices=("secure", "any"), default="secure",
                        help="where an unsigned SETUP_SIGNING may set the key: 'secure' (default) only on "
                             "the --tcp link (the wired port), 'any' on every link; a SETUP_SIGNING signed "
                             "with the current key is accepted on any link")
    parser.add_argument("--signing-store", metavar="FILE",
                        help="keep the signing key and timestamps in FILE across restarts (created if "
                             "missing; a key from SETUP_SIGNING is written there too)")
    parser.add_argument("--log-dir", default=None, metavar="DIR",
                        help="write ULog flight logs as DIR/YYYY-MM-DD/HH_MM_SS.ulg, one per armed period "
                             "(SDLOG_MODE 0, PX4's default) or per boot (SDLOG_MODE 1, 2); 'none' writes "
                             f"nothing; default: ${LOG_DIR_ENV} if set, else ./log/ as PX4 (none with --count > 1; "
                             "a fleet's vehicle i logs in DIR/vehicle_<i>/)")
    parser.add_argument("--log-level", choices=("debug", "info", "warning", "error"), default="info")
    return parser


def _parameters(args) -> dict[str, float]:
    """The parameters at start; ValueError names the flag (and the parameter and its range)."""
    p = params.with_overrides(params.vehicle_defaults(), {"dt": args.dt})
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
        p = scenarios.scenario_params(p, scenarios.SCENARIOS[args.paper])
    return p


def _resolve(host: str) -> None:
    """ValueError naming --target-host when the host has no IPv4 address."""
    import socket

    try:
        socket.getaddrinfo(host, None, socket.AF_INET, socket.SOCK_DGRAM)
    except OSError as exc:
        raise ValueError(f"--target-host: cannot resolve {host!r}: {exc.strerror or exc}") from None


def instance_ports(args) -> tuple[list[tuple[int, int]], list[int]]:
    """The UDP (remote, local) and TCP ports of `args`, shifted by the instance; ValueError naming
    the flag and the range its ports must be within when a shifted port would pass 65535."""
    shift = args.instance * protocol.INSTANCE_PORT_STEP
    udp = args.udp or ([] if args.tcp else [(protocol.GCS_PORT, 0), (protocol.API_PORT, 0)])
    highest = PORT_MAX - shift
    for flag, ports in (("--udp", [port for pair in udp for port in pair]), ("--tcp", args.tcp or [])):
        too_high = [port for port in ports if port > highest]
        if too_high:
            raise ValueError(f"argument {flag}: port {too_high[0]} + --instance {args.instance} passes {PORT_MAX}: "
                             f"with --instance {args.instance}, {flag} ports must be within [1, {highest}] "
                             f"(or --instance within [0, {min(INSTANCE_RANGE[1], PORT_MAX - max(ports))}])")
    return ([(remote + shift, local + shift if local else 0) for remote, local in udp],
            [port + shift for port in (args.tcp or [])])


def network_count(args) -> int:
    """How many MAVLink networks the fleet has: --count over --network-size, rounded up."""
    return -(-args.count // args.network_size)


def first_sysid(args) -> int:
    """The first vehicle's system id; ValueError naming the limit when a network would need 255."""
    first = protocol.VEHICLE_SYSID + args.instance if args.sysid is None else args.sysid
    per_network = min(args.count, args.network_size)
    last = first + per_network - 1
    if last <= SYSID_RANGE[1]:
        return first
    why = (f"but MAVLink system ids stop at {SYSID_RANGE[1]} (0 is broadcast, 255 the ground station's)")
    if args.count <= args.network_size:
        raise ValueError(f"argument --count: {args.count} vehicles from system id {first} need ids up to {last}, "
                         f"{why}: --count at most {SYSID_RANGE[1] - first + 1} with --sysid {first} "
                         f"(or --network-size at most {SYSID_RANGE[1] - first + 1}: several networks)")
    raise ValueError(f"argument --network-size: networks of {args.network_size} vehicles from system id {first} need "
                     f"ids up to {last}, {why}: --network-size must be within [1, {SYSID_RANGE[1] - first + 1}] "
                     f"with --sysid {first}")


def fleet_ports(args) -> tuple[list[list[tuple[int, int]]], int]:
    """A fleet's ground-station UDP ports (remote, local) per network and its first API port.
    One network: every --udp port (as before networks). Several: network k on the --udp port + k
    (local port + k too, if given), or the k-th of a list of one port per network. ValueError
    naming the flag when a port would pass 65535, the list does not fit the networks, or the API
    ports would take a ground-station port."""
    if args.tcp:
        raise ValueError("argument --tcp: not with --count > 1 (a fleet shares UDP ports; docs/fleet.md)")
    given = args.udp or [(protocol.GCS_PORT, 0)]
    m = network_count(args)
    if m == 1:
        networks = [given]
    elif len(given) == 1:
        remote, local = given[0]
        highest = max(remote, local)
        if highest + m - 1 > PORT_MAX:
            raise ValueError(f"argument --udp: {m} networks (--count {args.count}, --network-size "
                             f"{args.network_size}) use the ports {highest}..{highest + m - 1}, past {PORT_MAX}: "
                             f"--udp must be within [1, {PORT_MAX - m + 1}]")
        networks = [[(remote + k, local + k if local else 0)] for k in range(m)]
    elif len(given) != m:
        raise ValueError(f"argument --udp: {len(given)} ports for {m} networks (--count {args.count}, "
                         f"--network-size {args.network_size}): give one PORT (network k on PORT + k) or "
                         f"{m} of them, one per network")
    else:
        networks = [[pair] for pair in given]
    remotes = [remote for ports in networks for remote, _ in ports]
    if m > 1 and len(set(remotes)) != len(remotes):
        twice = next(port for port in remotes if remotes.count(port) > 1)
        raise ValueError(f"argument --udp: port {twice} is given to two networks: each network needs its own port")
    base = protocol.API_PORT + args.instance if args.api_port_base is None else args.api_port_base
    last = base + (args.count - 1) * protocol.FLEET_API_PORT_STEP
    if last > PORT_MAX:
        raise ValueError(f"argument --api-port-base: {base} + {args.count - 1} passes {PORT_MAX}: "
                         f"--api-port-base must be within [1, {PORT_MAX - args.count + 1}] for --count {args.count}")
    taken = [port for ports in networks for pair in ports for port in pair if base <= port <= last]
    if taken:
        raise ValueError(f"argument --api-port-base: the API ports {base}..{last} of --count {args.count} include "
                         f"the ground-station port {taken[0]}; choose --api-port-base above {max(taken)} "
                         f"or at most {min(taken) - args.count}")
    return networks, base


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=args.log_level.upper(), stream=sys.stderr,
                        format="%(asctime)s %(name)s %(levelname)s: %(message)s")
    from sitl.mav.server import home_from_text

    try:
        homes = None
        if args.fleet:
            from sitl.fleetcli import load_homes

            homes = load_homes(args.fleet)
            if args.count not in (None, len(homes)):
                raise ValueError(f"argument --fleet: {args.fleet} has {len(homes)} homes but --count is {args.count}")
            args.count = len(homes)
        args.count = 1 if args.count is None else args.count
        sysid = first_sysid(args)
        ports = fleet_ports(args) if args.count > 1 else instance_ports(args)
        home = home_from_text(args.home) if homes is None else homes[0]
        p = _parameters(args)
        _resolve(args.target_host)
        signing = _signing(args, fleet=args.count > 1)
    except ValueError as exc:
        parser.error(str(exc))  # usage and the message, exit 2, as for any other bad flag
    from sitl.mav import coldstart

    coldstart.announce_compiles()
    if args.log_dir is None:
        args.log_dir = "none" if args.count > 1 else os.environ.get(LOG_DIR_ENV) or DEFAULT_LOG_DIR
    if args.count > 1:
        from sitl import fleetcli

        return fleetcli.serve(args, p, home, sysid, *ports, homes=homes, signing=signing)
    return _serve(args, p, home, sysid, *ports, signing)


def _signing(args, fleet: bool = False):
    """The vehicle's signing from --signing-key / --signing-store (a fleet's: one key for every
    vehicle, or None without any --signing-* flag: the vehicles do not sign and, with no secure
    link, no SETUP_SIGNING can turn it on); ValueError names the flag."""
    from sitl.mav.signing import FleetSigning, SetupPolicy, Signing, Store, key_from_text

    if fleet and args.signing_key is None and not args.signing_store and args.signing_setup == "secure":
        return None
    key = None
    if args.signing_key is not None:
        try:
            key = key_from_text(args.signing_key)
        except ValueError as exc:
            raise ValueError(f"argument --signing-key: {exc}") from None
    try:
        return (FleetSigning if fleet else Signing)(key, Store(args.signing_store) if args.signing_store else None,
                                                    setup=SetupPolicy(args.signing_setup))
    except ValueError as exc:
        raise ValueError(f"argument --signing-store: {exc}") from None


def _serve(args, p: dict[str, float], home, sysid: int, udp: list[tuple[int, int]], tcp: list[int],
           signing) -> int:
    """One vehicle. Paced, it starts on the interpreted kernels while they compile in the background
    (sitl.mav.coldstart); lock-step runs compiled code from its first period."""
    import numpy as np

    from sitl import jit, realtime
    from sitl.mav import coldstart
    from sitl.mav.context import Identity
    from sitl.mav.link import LinkError, open_link
    from sitl.mav.mavlink import mavlink
    from sitl.mav.scheduler import StreamScheduler
    from sitl.mav.server import Server
    from sitl.flight.vehicle import Vehicle

    try:
        link = open_link(udp, args.target_host, tcp, sysid, protocol.VEHICLE_COMPID, signing=signing)
    except LinkError as exc:
        print(f"sitl-quad: error: {exc}", file=sys.stderr)
        return 2
    autopilot = mavlink.MAV_AUTOPILOT_PX4 if args.autopilot == "px4" else mavlink.MAV_AUTOPILOT_GENERIC
    build = None
    if not args.lockstep:
        build = coldstart.Build(coldstart.Setup(p, args.paper, sysid, tuple(home)), args.log_level.upper())
        jit.use_interpreted()
    vehicle = Vehicle(p, np.random.default_rng(args.seed), paper=args.paper)
    server = Server(vehicle, link, Identity(sysid, protocol.VEHICLE_COMPID, autopilot, home),
                    StreamScheduler(protocol.STREAM_PROFILES[args.streams]))
    flight_log = None
    if args.log_dir != "none":
        from pathlib import Path

        from sitl.mav.flightlog import FlightLog

        flight_log = FlightLog(Path(args.log_dir), sysid, protocol.VEHICLE_COMPID, mavlink.MAV_TYPE_QUADROTOR)
        server.flight_log = flight_log
        server.handlers.ctx.logs.log_dir = Path(args.log_dir)
    if build is not None:
        server = coldstart.Switch(server, build)
    log.info("system %d, component %d, %s, T = %g s, home %.7f,%.7f,%g", sysid, protocol.VEHICLE_COMPID,
             args.autopilot, p["dt"], home.lat0_deg, home.lon0_deg, home.alt0_m)
    if signing.enabled:
        print("signing on")

    def close() -> None:
        if flight_log is not None:
            flight_log.close()
        if build is not None:
            build.close()
        signing.save()
        link.close()

    return realtime.run(server, args, p["dt"], link.sockets, close)


if __name__ == "__main__":
    sys.exit(main())
