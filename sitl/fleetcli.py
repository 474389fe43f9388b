"""sitl-quad --count N: build the fleet from the command line and run it (sitl.cli calls serve)."""

from __future__ import annotations

import gc
import logging
import resource
import sys
import tomllib
from pathlib import Path

import numpy as np

from sitl import realtime
from sitl.flight.vehicle import fleet_of
from sitl.mav import protocol
from sitl.mav.fleetserver import grid_homes, open_fleet
from sitl.mav.context import Identity
from sitl.mav.link import LinkError
from sitl.mav.mavlink import mavlink

log = logging.getLogger("sitl-quad")


def load_homes(path: str) -> list:
    """The homes of a --fleet TOML file (`[[vehicle]]` tables, each `home = "LAT,LON,ALT"`, in
    vehicle order); ValueError naming --fleet, the file and the entry."""
    from sitl.mav.server import home_from_text

    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ValueError(f"argument --fleet: cannot read {path}: {getattr(exc, 'strerror', None) or exc}") from None
    vehicles = data.get("vehicle")
    if not isinstance(vehicles, list) or not vehicles:
        raise ValueError(f"argument --fleet: {path} has no [[vehicle]] tables")
    homes = []
    for i, entry in enumerate(vehicles):
        if not isinstance(entry, dict) or not isinstance(entry.get("home"), str):
            raise ValueError(f"argument --fleet: {path} vehicle {i}: needs home = \"LAT,LON,ALT\"")
        try:
            homes.append(home_from_text(entry["home"]))
        except ValueError as exc:
            raise ValueError(f"argument --fleet: {path} vehicle {i}: {str(exc).replace('--home', 'home')}") from None
    return homes


def serve(args, p: dict[str, float], home, first_sysid: int, networks: list[list[tuple[int, int]]],
          api_base: int, homes: list | None = None, signing=None) -> int:
    """Vehicle i: network i // --network-size, system id first_sysid + i mod --network-size, home on
    the --spacing grid (or homes[i]), seed --seed + i, its own copy of the parameters; all stepped
    at once, paced or lock-step as a single vehicle. `networks`: each network's ground-station
    (remote, local) ports (sitl.cli.fleet_ports); `signing` a sitl.mav.signing.FleetSigning or None."""
    n, size = args.count, args.network_size
    autopilot = mavlink.MAV_AUTOPILOT_PX4 if args.autopilot == "px4" else mavlink.MAV_AUTOPILOT_GENERIC
    homes = grid_homes(home, n, args.spacing) if homes is None else homes
    idents = [Identity(first_sysid + i % size, protocol.VEHICLE_COMPID, autopilot, homes[i]) for i in range(n)]
    fleet = fleet_of([dict(p) for _ in range(n)], [np.random.default_rng(args.seed + i) for i in range(n)],
                  [args.paper] * n)
    try:
        open_files(n + sum(len(ports) for ports in networks) + SPARE_DESCRIPTORS)
        server = open_fleet(fleet, idents, networks[0], api_base, args.target_host,
                            protocol.STREAM_PROFILES[args.streams], networks=networks, network_size=size,
                            signing=signing, verbose=args.verbose)
    except LinkError as exc:
        print(f"sitl-quad: error: {exc}", file=sys.stderr)
        return 2
    log.info("fleet of %d in %d network(s) of up to %d: system ids %d..%d, %s, T = %g s, homes %g m apart "
             "from %.7f,%.7f,%g", n, len(server.networks), size, first_sysid, first_sysid + min(n, size) - 1,
             args.autopilot, p["dt"], args.spacing, home.lat0_deg, home.lon0_deg, home.alt0_m)
    server.resting = True  # only the wire acts on the vehicles
    if args.log_dir != "none":
        attach_flight_logs(server, Path(args.log_dir))
    freeze_heap()
    return realtime.run(server, args, p["dt"], server.sockets, server.close)


def attach_flight_logs(server, log_dir: Path) -> None:
    """Vehicle i's flight logs (and its log download) in DIR/vehicle_<i>/ (i from 0, in --count's
    order: a fleet's networks repeat system ids); FleetServer logs them every period."""
    from sitl.mav.flightlog import FlightLog

    for i, s in enumerate(server.servers):
        folder = log_dir / f"vehicle_{i}"
        s.flight_log = FlightLog(folder, s.ident.sysid, s.ident.compid, mavlink.MAV_TYPE_QUADROTOR)
        s.handlers.ctx.logs.log_dir = folder
    server.logging = list(server.servers)


SPARE_DESCRIPTORS = 64
"""File descriptors beyond the fleet's sockets (stdio, the selector, the numba cache, logs)."""


def open_files(needed: int) -> None:
    """Raise the soft limit of open files to `needed` (one socket per vehicle, one per network
    port): LinkError naming --count when the hard limit is lower."""
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if needed <= soft:
        return
    if hard != resource.RLIM_INFINITY and needed > hard:
        raise LinkError(f"--count: the fleet needs {needed} open files (a socket per vehicle and per network), "
                        f"the limit is {hard} (ulimit -Hn)")
    resource.setrlimit(resource.RLIMIT_NOFILE, (needed, hard))


GC_THRESHOLD = (20000, 20, 20)
"""The cyclic collector's thresholds for a fleet (Python's are (700, 10, 10)): a 1000-vehicle
period allocates tens of thousands of short-lived, acyclic objects (freed by their reference
counts), and a young collection every 700 of them, each promoting the survivors of the period,
cost 15-20 % of the period (benchmarks/bench_fleet.py, measured with the collector off)."""


def freeze_heap() -> None:
    """Move everything built so far (a thousand vehicles' objects) out of the cyclic garbage
    collector's sight: its full collections would otherwise walk them all every few seconds,
    about 15 % of a 1000-vehicle fleet's period (benchmarks/bench_fleet.py); and collect the
    young generations less often (GC_THRESHOLD)."""
    gc.collect()
    gc.freeze()
    gc.set_threshold(*GC_THRESHOLD)
