"""sitl-quad --count N: build the fleet from the command line and run it (sitl.cli calls serve)."""

from __future__ import annotations

import logging
import sys

import numpy as np

from sitl import cli
from sitl.fleet import Fleet
from sitl.mav import protocol
from sitl.mav.fleetserver import grid_homes, open_fleet
from sitl.mav.handlers import Identity
from sitl.mav.link import LinkError
from sitl.mav.mavlink import mavlink

log = logging.getLogger("sitl-quad")


def serve(args, p: dict[str, float], home, first_sysid: int, shared_ports: list[tuple[int, int]],
          api_base: int) -> int:
    """Vehicle i: system id first_sysid + i, home on the --spacing grid, seed --seed + i, its own
    copy of the parameters; all stepped at once, paced or lock-step as a single vehicle."""
    n = args.count
    autopilot = mavlink.MAV_AUTOPILOT_PX4 if args.autopilot == "px4" else mavlink.MAV_AUTOPILOT_GENERIC
    homes = grid_homes(home, n, args.spacing)
    idents = [Identity(first_sysid + i, protocol.VEHICLE_COMPID, autopilot, homes[i]) for i in range(n)]
    fleet = Fleet([dict(p) for _ in range(n)], [np.random.default_rng(args.seed + i) for i in range(n)],
                  [args.paper] * n)
    try:
        server = open_fleet(fleet, idents, shared_ports, api_base, args.target_host,
                            protocol.STREAM_PROFILES[args.streams])
    except LinkError as exc:
        print(f"sitl-quad: error: {exc}", file=sys.stderr)
        return 2
    log.info("fleet of %d: system ids %d..%d, %s, T = %g s, homes %g m apart from %.7f,%.7f,%g", n, first_sysid,
             first_sysid + n - 1, args.autopilot, p["dt"], args.spacing, home.lat0_deg, home.lon0_deg, home.alt0_m)
    return cli.run(server, args, p["dt"], server.sockets, server.close)
