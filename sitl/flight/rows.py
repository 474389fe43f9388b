"""Every vehicle's per-period state as rows of arrays, advanced by one compiled call per period:
a single vehicle is a fleet of one.

`Fleet` holds the onboard loop state of n vehicles as arrays with a leading axis (n, ...); it is
authoritative, and each vehicle (sitl.flight.vehicle.Vehicle, a `Row` of it) reads and writes
its row through views, so nothing is stacked or unstacked per period. A period (`step`) is:
every vehicle `prepare()`s (failsafes, navigation, its reference and noise), one
`kernels.step_fleet` call advances all rows, every battery discharges at once
(`battery.discharged_rows`), and the few vehicles outside the flight envelope crash
(`check_envelope`). Vehicle i draws its twelve uniforms per period from its own generator
(`sensors.SeededBatch`: the numbers twelve calls of rng.random(12) would give), so vehicle i of
a fleet is bit-identical to a fleet of one with its seed (tests/test_fleet_twins.py).

Parameters: each row has its own packed parameters and battery row, rebuilt for a vehicle whose
parameters changed (`params_changed`, which the wire's PARAM_SET and reboot call), and its own
noise amplitudes, reloaded whenever the noise its `prepare()` chose for the period changes.

Paper frame, simulated time, no I/O and no clock.
"""

from __future__ import annotations

import logging
from typing import Protocol

import numpy as np

from sitl import battery, kernels, loop, packing, sensors
from sitl.flight.envelope import breach_code, outside_envelope

log = logging.getLogger(__name__)

_STATE_SHAPES = {"x": (12,), "xh": (6, 2), "P": (6, 2, 2), "acc_cmd": (6,), "omega": (4,),
                 "ad": (6, kernels.N_AD)}
_RECORD_SHAPES = {"y": (6,), "est": (12,), "nu": (6,), "S": (6,), "u": (4,), "s": (4,), "truth_acc": (6,)}


IDLE = 1
"""Vehicle.prepare: disarmed, the fleet writes the idle reference (Fleet._idle)."""
RESTING = 2
"""Vehicle.prepare: IDLE, and its next prepare() would do nothing but the same unless something
acts on the vehicle (a command, a parameter, a reboot, its battery level, a crash): a fleet
stepped with `changed` (Fleet.step) skips it until then."""


class Stepped(Protocol):
    """What the rows need of a vehicle each period (sitl.flight.vehicle.Vehicle)."""

    p: dict
    rng: np.random.Generator
    ref: object
    armed: bool
    period_noise: sensors.NoiseModel

    def prepare(self) -> int:
        """The period's mode logic: 0, IDLE (disarmed: the fleet writes its idle reference,
        Fleet._idle) or RESTING (IDLE, and nothing else to do until acted on)."""
        ...

    def check_envelope(self) -> None: ...


class _Buffer:
    """One copy of the fleet's loop state: arrays (n, ...) named as loop.VehicleState's fields."""

    def __init__(self, n: int):
        for name, shape in _STATE_SHAPES.items():
            setattr(self, name, np.zeros((n,) + shape))

    def arrays(self) -> tuple[np.ndarray, ...]:
        return tuple(getattr(self, name) for name in _STATE_SHAPES)


class Fleet:
    """The rows of n vehicles, all with the control period dt (s). Vehicles attach themselves
    (`attach`, in order: row i is the i-th); `step` advances all of them."""

    def __init__(self, n: int, dt: float):
        if n < 1:
            raise ValueError(f"a fleet needs at least one vehicle, got {n}")
        self.n = n
        self.dt = float(dt)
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
        self.prepared: list[int] | None = None
        """The rows the last step prepared or crashed (None: all of them): only their vehicles'
        mode and messages can have changed in it."""
        self._resting = np.zeros(n, dtype=bool)
        """The rows whose last prepare() returned RESTING (sitl.flight.vehicle), with nothing
        acting on them since: step(changed) skips their prepare."""
        self.vehicles: list[Stepped] = []
        self._uniforms: sensors.SeededBatch | None = None
        """Each vehicle's generator drawn ahead in blocks, served in order (built at the first step)."""
        self._one: _OneRow | None = None
        """A fleet of one's row views for its scalar kernels (built at the first step)."""

    def attach(self, vehicle: Stepped) -> int:
        """Register the next vehicle; returns its row."""
        if len(self.vehicles) == self.n:
            raise ValueError(f"the fleet's {self.n} rows are taken")
        if float(vehicle.p["dt"]) != self.dt:
            raise ValueError(f"every vehicle of a fleet runs the same control period, got "
                             f"{sorted({self.dt, float(vehicle.p['dt'])})}")
        self.vehicles.append(vehicle)
        return len(self.vehicles) - 1

    # ----- the rows the vehicles see --------------------------------------------------------------
    @property
    def current(self) -> _Buffer:
        return self._buffers[self._parity]

    @property
    def previous(self) -> _Buffer:
        """The state before the last step (the truth of the last sample)."""
        return self._buffers[1 - self._parity]

    def views(self, i: int) -> tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...]]:
        """Row i of both buffers' state arrays (views)."""
        return tuple(tuple(a[i] for a in buf.arrays()) for buf in self._buffers)

    # ----- one period -----------------------------------------------------------------------------
    def step(self, changed: list[int] | None = None) -> None:
        """One control period for every vehicle: prepare all, one compiled step, the envelope.

        `changed`: the driver vouches that nothing acted on any vehicle since the last step but
        on these rows (commands, parameters, reboots: what arrives over the wire, see
        sitl.mav.fleetserver.FleetServer.resting); the vehicles whose last prepare() returned
        RESTING and that are not among them are not prepared (what they would do is what they
        did: their idle reference, written with the others). None: every vehicle prepares."""
        if len(self.vehicles) != self.n:
            raise ValueError(f"{len(self.vehicles)} of the fleet's {self.n} vehicles attached")
        refs, noises, vehicles = self._refs, self._noise, self.vehicles
        ref_pos, ref_vel, ref_acc, armed = self.ref_pos, self.ref_vel, self.ref_acc, self.armed
        resting = self._resting
        if changed is None:
            resting[:] = False
            idle, awake = [], range(self.n)
            self.prepared = None
        else:
            resting[changed] = False
            idle, awake = np.flatnonzero(resting).tolist(), np.flatnonzero(~resting).tolist()
            self.prepared = awake
        for i in awake:
            v = vehicles[i]
            state = v.prepare()
            if state:
                idle.append(i)
                refs[i] = None
                if state == RESTING and changed is not None:
                    resting[i] = True
            else:
                ref = v.ref
                if ref is not refs[i]:
                    refs[i] = ref
                    ref_pos[i], ref_vel[i], ref_acc[i] = ref.pos, ref.vel, ref.acc
                armed[i] = v.armed
            noise = v.period_noise
            if noise is not noises[i] and noise != noises[i]:
                self._set_noise(i, noise)
        if idle:
            self._idle(idle)
        if self._stale:
            self._refresh(self._stale)
            self._stale.clear()
        if self.n == 1:
            self._step_one(vehicles[0])
            return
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
            if resting[i]:
                resting[i] = False
                self.prepared.append(i)
            vehicles[i].check_envelope()

    def _idle(self, rows: list[int]) -> None:
        """The reference of the disarmed vehicles `rows` (their prepare() returned IDLE or RESTING), at once:
        the estimate's position and heading, at rest (PositionControl.idle's values), unarmed."""
        if len(rows) == self.n:
            rows = slice(None)
        xh = self._buffers[self._parity].xh
        self.ref_pos[rows] = xh[rows, :, 0]
        self.ref_pos[rows, 3:5] = 0.0
        self.ref_vel[rows] = 0.0
        self.ref_acc[rows] = 0.0
        self.armed[rows] = False

    def _step_one(self, v: Stepped) -> None:
        """The period of a fleet of one on its row's views, with the scalar forms of the same
        compiled steps (kernels.step_one, battery.discharged_by_rotors, envelope.breach_code):
        bit-identical to a row of a larger fleet (tests/test_fleet_twins.py), at a single
        vehicle's cost (no per-row arrays to build each period)."""
        if self._one is None:
            self._one = _OneRow(self, v)
        one, parity = self._one, self._parity
        cur, nxt = one.state[parity], one.state[1 - parity]
        amp = self.amp
        on = 1.0 if self.k * self.dt >= self.noise_start_s[0] else 0.0
        bad = kernels.step_one(*cur, one.ref_pos, one.ref_vel, one.ref_acc, bool(v.armed), one.draws.random((12,)),
                               on, amp[0, 0], amp[1, 0], amp[2, 0], one.c, *nxt, *one.record, cur[0])
        if bad:
            self.fault[0] = True
        self._parity = 1 - parity
        self.k += 1
        self._noise_at = self.k  # step_one wrote the held Q, R
        state, voltage, current = battery.discharged_by_rotors(
            battery.BatteryState(float(self.bat_charge_c[0]), float(self.bat_energy_j[0]), self.bat_levels[0]),
            nxt[4], self.dt, self.bat_params)
        if state.warning is not self.bat_levels[0]:
            self.bat_levels[0] = state.warning
            self.bat_warning[0] = int(state.warning)
        self.bat_charge_c[0], self.bat_energy_j[0] = state.charge_c, state.energy_j
        self.bat_load[0, 0], self.bat_load[1, 0] = voltage, current
        self.bat_loaded[0] = True
        if breach_code(nxt[0]) != 0:
            if self._resting[0]:
                self._resting[0] = False
                self.prepared.append(0)
            v.check_envelope()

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
            self._resting[i] = False  # its battery failsafe may have something to say
        self.bat_charge_c, self.bat_energy_j, self.bat_warning = charge, energy, warning
        self.bat_load[0], self.bat_load[1] = voltage, current
        self.bat_loaded[:] = True

    def _draw(self) -> None:
        """This period's twelve uniforms per vehicle, from each vehicle's own generator: the
        numbers twelve calls of rng.random(12) would give a single vehicle, in the same order."""
        if self._uniforms is None:
            self._uniforms = sensors.SeededBatch.of_generators([v.rng for v in self.vehicles])
        self._draws = self._uniforms.random((self.n, 12))

    def _refresh(self, rows) -> None:
        """The packed parameters and battery row of the vehicles whose parameters changed."""
        for i in rows:
            p = self.vehicles[i].p
            self.c[i] = packing.packed(p)
            self.bat_params[:, i] = battery.row_values(p)

    def _set_noise(self, i: int, noise: sensors.NoiseModel) -> None:
        """Vehicle i's noise for this period (the NoiseModel its prepare() chose): reloaded
        whenever it changes, as qstep's process noise switching on mid-run or a changed
        SIM_NOISE_* parameter."""
        self.noise_start_s[i] = noise.start_s
        self.amp[:, i] = noise.meas_pos_m, noise.meas_ang_rad, noise.proc_acc
        self._noise[i] = noise

    def params_changed(self, i: int) -> None:
        """Vehicle i's parameters changed: its packed row and battery row are rebuilt before the next step."""
        self._stale.add(i)


class _OneRow:
    """The views a fleet of one steps on: its state rows in both buffers, its reference, packed
    parameters and record rows, and its generator drawn ahead (sensors.DrawnAhead: the same
    numbers as SeededBatch's row)."""

    def __init__(self, fleet: Fleet, v: Stepped):
        self.state = fleet.views(0)
        self.ref_pos, self.ref_vel, self.ref_acc = fleet.ref_pos[0], fleet.ref_vel[0], fleet.ref_acc[0]
        self.c = fleet.c[0]
        rec = fleet.record
        self.record = (rec["y"][0], rec["est"][0], rec["nu"][0], rec["S"][0], rec["u"][0], rec["s"][0],
                       rec["truth_acc"][0], fleet._q[0], fleet._r[0])
        self.draws = sensors.DrawnAhead.of_generator(v.rng)
        y, est, nu, S, u, s, truth_acc, q, r = self.record
        self.sample_rows = tuple((self.state[1 - parity][0], y, est, self.state[parity][2], nu, S, u, s, truth_acc,
                                  q, r) for parity in (0, 1))
        """loop.Sample's fields after t, by the parity of the current buffer (Row.last_sample)."""


class Row:
    """Vehicle `index`'s row of `fleet` as the loop's named types: `state` (a loop.VehicleState of
    views, built once per period; writing it, at a reboot or a crash, copies into the row),
    `last_sample` (a loop.Sample of the fleet's record, valid until the next period), the battery.
    The base of sitl.flight.vehicle.Vehicle."""

    def __init__(self, fleet: Fleet, index: int):
        self.fleet = fleet
        self.index = index
        self._views = fleet.views(index)
        self._state_at = -1
        self._state: loop.VehicleState | None = None
        self._sample_at = -1
        self._sample: loop.Sample | None = None
        self._no_sample_at = 0
        """The fleet's k at which last_sample was set to None (a reset): None until the next step."""
        self._battery_at = -1
        self._battery: battery.BatteryState | None = None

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
        if self._sample_at != f.k and f._one is not None:
            self._sample = loop.Sample((f.k - 1) * f.dt, *f._one.sample_rows[f._parity])
            self._sample_at = f.k
        elif self._sample_at != f.k:
            i, rec = self.index, f.record
            q, r = f.held_noise()
            self._sample = loop.Sample((f.k - 1) * f.dt, f.previous.x[i], rec["y"][i], rec["est"][i],
                                       f.current.P[i], rec["nu"][i], rec["S"][i], rec["u"][i], rec["s"][i],
                                       rec["truth_acc"][i], q[i], r[i])
            self._sample_at = f.k
        return self._sample

    def forget_sample(self) -> None:
        """No last sample until the next step (a reset)."""
        self._no_sample_at = self.fleet.k

    @property
    def has_sample(self) -> bool:
        """The fleet's record holds this vehicle's last period (not so right after a reset)."""
        return self._no_sample_at != self.fleet.k

    @property
    def last_sample_t(self) -> float:
        """Simulated time of the last sample (s; 0 before the first)."""
        f = self.fleet
        return 0.0 if self._no_sample_at == f.k else (f.k - 1) * f.dt

    @property
    def t(self) -> float:
        """Simulated time of the next sample (s)."""
        return self.fleet.k * self.fleet.dt

    @property
    def controller_fault(self) -> bool:
        """True once the controller produced a non-finite command (sticky until reboot)."""
        return bool(self.fleet.fault[self.index])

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
        f.bat_loaded[i] = False
        self._battery_at = -1

    @property
    def battery_warning(self) -> battery.BatteryWarning:
        """The worst battery level reached (read by the failsafes every period)."""
        return self.fleet.bat_levels[self.index]

    @property
    def battery_load(self) -> tuple[float, float] | None:
        """(terminal voltage V, current A) of the last period, None before the first."""
        f, i = self.fleet, self.index
        return (float(f.bat_load[0, i]), float(f.bat_load[1, i])) if f.bat_loaded[i] else None

