"""Many vehicles in one process, advanced by one compiled call per control period.

`Fleet` holds the onboard loop state of n vehicles as arrays with a leading axis (n, ...): it is
authoritative, and each `FleetVehicle` (a `sitl.vehicle.Vehicle`: its own modes, failsafes,
parameters, setpoints and random generator) reads and writes its row through views, so no state
is stacked or unstacked per period. A period is: every vehicle `prepare()`s (mode logic, its
reference), one `kernels.step_fleet` call advances all rows, every battery discharges at once
(`battery.discharged_rows`), and the few vehicles outside the flight envelope crash
(`check_envelope`). The kernel runs the same `kernels.vehicle_period` as a
single vehicle, and vehicle i draws its twelve uniforms per period from its own generator in the
order `loop.step` does, so vehicle i of a fleet is bit-identical to a single vehicle with its
seed (tests/test_fleet.py).

Per-vehicle parameters: each row has its own packed parameters, rebuilt only for a vehicle whose
parameters changed (`FleetVehicle.params_changed`, which the wire's PARAM_SET and reboot call),
and its own noise amplitudes, reloaded whenever the noise its `prepare()` chose for the period
(`Vehicle.period_noise`, what a single vehicle passes to `loop.step`) differs from the last.

Paper frame, simulated time, no I/O and no clock, as sitl.vehicle.
"""

from __future__ import annotations

import logging
import math
from typing import Sequence

import numpy as np

from sitl import batch, battery, kernels, loop, packing, sensors
from sitl import vehicle as vehicle_mod
from sitl.vehicle import Vehicle

log = logging.getLogger(__name__)

_STATE_SHAPES = {"x": (12,), "xh": (6, 2), "P": (6, 2, 2), "acc_cmd": (6,), "omega": (4,),
                 "ad": (6, kernels.N_AD)}
_RECORD_SHAPES = {"y": (6,), "est": (12,), "nu": (6,), "S": (6,), "u": (4,), "s": (4,), "truth_acc": (6,)}


class _Buffer:
    """One copy of the fleet's loop state: arrays (n, ...) named as loop.VehicleState's fields."""

    def __init__(self, n: int):
        for name, shape in _STATE_SHAPES.items():
            setattr(self, name, np.zeros((n,) + shape))

    def arrays(self) -> tuple[np.ndarray, ...]:
        return tuple(getattr(self, name) for name in _STATE_SHAPES)


class Fleet:
    """n vehicles' onboard loops as one batch. ps: each vehicle's live parameter mapping (all with
    the same control period dt, s); rngs: each vehicle's generator; papers: the paper scenario
    each starts (None: none)."""

    def __init__(self, ps: Sequence[dict], rngs: Sequence[np.random.Generator],
                 papers: Sequence[str | None] | None = None):
        n = len(ps)
        if n < 1 or len(rngs) != n:
            raise ValueError(f"a fleet needs one parameter mapping and one generator per vehicle, "
                             f"got {n} and {len(rngs)}")
        dts = {float(p["dt"]) for p in ps}
        if len(dts) != 1:
            raise ValueError(f"every vehicle of a fleet runs the same control period, got {sorted(dts)}")
        self.n = n
        self.dt = dts.pop()
        self.k = 0
        """Index of the next sample of every vehicle (t = k dt)."""
        self._buffers = (_Buffer(n), _Buffer(n))
        self._parity = 0
        """Which buffer holds the current state; the other one receives the next step."""
        self.fault = np.zeros(n, dtype=bool)
        self.ref_pos, self.ref_vel, self.ref_acc = np.zeros((n, 6)), np.zeros((n, 6)), np.zeros((n, 6))
        self.armed = np.zeros(n, dtype=bool)
        self.noise_start_s = np.zeros(n)
        self.amp = np.zeros((3, n))
        """Rows: measurement half-widths of position (m) and angle (rad), process noise (m/s^2, rad/s^2)."""
        self.c = np.zeros((n, kernels.N_PACKED))
        self.bat_params = np.zeros((len(battery.ROW_SYMBOLS), n))
        """battery.row_values of each vehicle, one column per vehicle."""
        self.bat_charge_c, self.bat_energy_j = np.zeros(n), np.zeros(n)
        self.bat_warning = np.zeros(n, dtype=np.int64)
        self.bat_levels = [battery.BatteryWarning.NONE] * n
        """bat_warning as BatteryWarning, kept up to date when a level changes."""
        self.bat_load = np.zeros((2, n))
        """Terminal voltage (V) and current (A) of the last period, per vehicle."""
        self.bat_loaded = np.zeros(n, dtype=bool)
        """False until a vehicle's first period after start or reboot (its reading is then unloaded)."""
        self.record = {name: np.zeros((n,) + shape) for name, shape in _RECORD_SHAPES.items()}
        self._bad = np.zeros(n, dtype=bool)
        self._q, self._r = np.zeros((n, 6)), np.zeros((n, 6))
        self._noise_at = -1
        self._draws = np.zeros((n, 12))
        self._refs: list = [None] * n
        self._noise: list = [None] * n
        self._stale: set[int] = set(range(n))
        self.vehicles: list[FleetVehicle] = []
        for i, (p, rng) in enumerate(zip(ps, rngs)):
            self.vehicles.append(FleetVehicle(self, i, p, rng, None if papers is None else papers[i]))
        self._uniforms = batch.SeededBatch.of_generators([v.rng for v in self.vehicles])
        """Each vehicle's generator drawn ahead in blocks, served in order (as a Monte Carlo batch)."""

    # ----- the rows the vehicles see --------------------------------------------------------------
    @property
    def current(self) -> _Buffer:
        return self._buffers[self._parity]

    @property
    def previous(self) -> _Buffer:
        """The state before the last step (the truth of the last sample)."""
        return self._buffers[1 - self._parity]

    # ----- one period -----------------------------------------------------------------------------
    def step(self) -> None:
        """One control period for every vehicle: prepare all, one compiled step, the envelope."""
        refs, noises, vehicles = self._refs, self._noise, self.vehicles
        ref_pos, ref_vel, ref_acc, armed = self.ref_pos, self.ref_vel, self.ref_acc, self.armed
        for i, v in enumerate(vehicles):
            v.prepare()
            ref = v.ref
            if ref is not refs[i]:
                refs[i] = ref
                ref_pos[i], ref_vel[i], ref_acc[i] = ref.pos, ref.vel, ref.acc
            armed[i] = v.armed
            noise = v.period_noise
            if noise is not noises[i] and noise != noises[i]:
                self._set_noise(i, noise)
        if self._stale:
            self._refresh(self._stale)
            self._stale.clear()
        self._draw()
        t = self.k * self.dt
        on = (t >= self.noise_start_s).astype(np.float64)
        cur, nxt = self._buffers[self._parity], self._buffers[1 - self._parity]
        rec = self.record
        kernels.step_fleet(cur.x, cur.xh, cur.P, cur.acc_cmd, cur.omega, cur.ad, ref_pos, ref_vel, ref_acc, armed,
                           self._draws, on, self.amp[0], self.amp[1], self.amp[2], self.c, *nxt.arrays(),
                           rec["y"], rec["est"], rec["nu"], rec["S"], rec["u"], rec["s"], rec["truth_acc"], self._bad)
        self.fault |= self._bad
        self._parity = 1 - self._parity
        self.k += 1
        self._discharge()
        for i in np.flatnonzero(outside_envelope(nxt.x)).tolist():
            vehicles[i].check_envelope()

    def held_noise(self) -> tuple[np.ndarray, np.ndarray]:
        """(Q, R) (n, 6) every estimator holds after the last step (kernels.noise_of, once per
        period, when a sample is first read)."""
        if self._noise_at != self.k:
            kernels.noise_of(self.current.ad, self._q, self._r)
            self._noise_at = self.k
        return self._q, self._r

    def _discharge(self) -> None:
        """Every battery after this period's step, at once (battery.discharged_rows)."""
        charge, energy, warning, voltage, current = battery.discharged_rows(
            self.bat_charge_c, self.bat_energy_j, self.bat_warning, self.current.omega, self.dt, self.bat_params)
        for i in np.flatnonzero(warning != self.bat_warning).tolist():
            self.bat_levels[i] = battery.BatteryWarning(int(warning[i]))
        self.bat_charge_c, self.bat_energy_j, self.bat_warning = charge, energy, warning
        self.bat_load[0], self.bat_load[1] = voltage, current
        self.bat_loaded[:] = True

    def _draw(self) -> None:
        """This period's twelve uniforms per vehicle, from each vehicle's own generator: the
        numbers twelve calls of rng.random(12) would give a single vehicle, in the same order."""
        self._draws = self._uniforms.random((len(self.vehicles), 12))

    def _refresh(self, rows) -> None:
        """The packed parameters and battery row of the vehicles whose parameters changed."""
        for i in rows:
            v = self.vehicles[i]
            self.c[i] = packing.packed(v.p)
            self.bat_params[:, i] = battery.row_values(v.p)

    def _set_noise(self, i: int, noise: sensors.NoiseModel) -> None:
        """Vehicle i's noise for this period (the NoiseModel its prepare() chose, as a single
        vehicle passes it to loop.step): reloaded whenever it changes, as qstep's process noise
        switching on mid-run or a changed SIM_NOISE_* parameter."""
        self.noise_start_s[i] = noise.start_s
        self.amp[:, i] = noise.meas_pos_m, noise.meas_ang_rad, noise.proc_acc
        self._noise[i] = noise

    def params_changed(self, i: int) -> None:
        """Vehicle i's parameters changed: its packed row and battery row are rebuilt before the next step."""
        self._stale.add(i)


def outside_envelope(x: np.ndarray) -> np.ndarray:
    """(n,) bool: the rows of x (n, 12) that vehicle.envelope_breach would report (the same
    compiled check, vehicle.breach_rows)."""
    codes = np.empty(x.shape[0], dtype=np.int64)
    vehicle_mod.breach_rows(np.ascontiguousarray(x, dtype=np.float64), codes)
    return codes != 0


class FleetVehicle(Vehicle):
    """A Vehicle whose loop state and last sample are row `index` of a Fleet's arrays.

    `state` reads the row as a loop.VehicleState of views (built once per period) and writing it
    (a reboot, a crash) copies into the row; `last_sample` is built from the fleet's record when
    first read in a period. Everything else is Vehicle's.
    """

    def __init__(self, fleet: Fleet, index: int, p: dict, rng: np.random.Generator, paper: str | None = None):
        self.fleet = fleet
        self.index = index
        self._views = tuple(tuple(a[index] for a in buf.arrays()) for buf in fleet._buffers)
        self._state_at = -1
        self._state = None
        self._sample_at = -1
        self._sample = None
        self._no_sample_at = 0
        self._battery_at = -1
        self._battery = None
        """The fleet's k at which last_sample was set to None (a reset): None until the next step."""
        super().__init__(p, rng, paper)

    @property
    def state(self) -> loop.VehicleState:
        f = self.fleet
        if self._state_at != f.k:
            x, xh, P, acc_cmd, omega, ad = self._views[f._parity]
            self._state = loop.VehicleState(f.k, x, xh, P, acc_cmd, omega, f.fault[self.index], ad)
            self._state_at = f.k
        return self._state

    @state.setter
    def state(self, s: loop.VehicleState) -> None:
        f, i = self.fleet, self.index
        for row, value in zip(self._views[f._parity], (s.x, s.xh, s.P, s.acc_cmd, s.omega, s.ad)):
            row[...] = value
        f.fault[i] = bool(np.any(s.fault))
        self._state_at = -1

    @property
    def last_sample(self) -> loop.Sample | None:
        f = self.fleet
        if self._no_sample_at == f.k:
            return None
        if self._sample_at != f.k:
            i, rec = self.index, f.record
            q, r = f.held_noise()
            q, r = q[i], r[i]
            self._sample = loop.Sample((f.k - 1) * f.dt, f.previous.x[i], rec["y"][i], rec["est"][i],
                                       f.current.P[i], rec["nu"][i], rec["S"][i], rec["u"][i], rec["s"][i],
                                       rec["truth_acc"][i], q, r)
            self._sample_at = f.k
        return self._sample

    @last_sample.setter
    def last_sample(self, sample: loop.Sample | None) -> None:
        if sample is not None:
            raise ValueError("a fleet vehicle's sample is the fleet's record")
        self._no_sample_at = self.fleet.k

    @property
    def has_sample(self) -> bool:
        """The fleet's record holds this vehicle's last period (not so right after a reset)."""
        return self._no_sample_at != self.fleet.k

    @property
    def t(self) -> float:
        return self.fleet.k * self.p["dt"]

    @property
    def battery(self) -> battery.BatteryState:
        f, i = self.fleet, self.index
        if self._battery_at != f.k:
            self._battery = battery.BatteryState(float(f.bat_charge_c[i]), float(f.bat_energy_j[i]),
                                                 battery.BatteryWarning(int(f.bat_warning[i])))
            self._battery_at = f.k
        return self._battery

    @battery.setter
    def battery(self, state: battery.BatteryState) -> None:
        f, i = self.fleet, self.index
        f.bat_charge_c[i], f.bat_energy_j[i], f.bat_warning[i] = state.charge_c, state.energy_j, int(state.warning)
        f.bat_levels[i] = battery.BatteryWarning(state.warning)
        self._battery_at = -1

    @property
    def battery_warning(self) -> battery.BatteryWarning:
        return self.fleet.bat_levels[self.index]

    @property
    def battery_load(self) -> tuple[float, float] | None:
        f, i = self.fleet, self.index
        return (float(f.bat_load[0, i]), float(f.bat_load[1, i])) if f.bat_loaded[i] else None

    @battery_load.setter
    def battery_load(self, load: tuple[float, float] | None) -> None:
        if load is not None:
            raise ValueError("a fleet vehicle's battery load is the fleet's (Fleet._discharge)")
        self.fleet.bat_loaded[self.index] = False

    @property
    def controller_fault(self) -> bool:
        return bool(self.fleet.fault[self.index])

    @property
    def last_sample_t(self) -> float:
        f = self.fleet
        return 0.0 if self._no_sample_at == f.k else (f.k - 1) * f.dt

    def advance(self) -> loop.Sample:
        raise RuntimeError("a fleet vehicle advances with its fleet (Fleet.step)")

    def params_changed(self) -> None:
        self.fleet.params_changed(self.index)


def grid_offsets_m(n: int, spacing_m: float) -> list[tuple[float, float]]:
    """(north_m, east_m) of n homes on a square grid, spacing_m apart, row by row from the first."""
    side = max(1, math.ceil(math.sqrt(n)))
    return [((i // side) * spacing_m, (i % side) * spacing_m) for i in range(n)]

