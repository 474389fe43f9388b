"""What depends only on the parameters, computed once per parameter change for sitl.kernels.

`packed(p)` returns the float array the kernels read (layout: the index constants of
sitl.kernels). It is cached on the values of the parameters it reads, so a PARAM_SET (which
changes the live mapping in place) is seen at the next period without any call; `invalidate()`
drops the cache explicitly. Pure: no I/O, no clock.
"""

from __future__ import annotations

import operator
from typing import Mapping

import numpy as np

from sitl import kernels as k
from sitl import okf, smc

SYMBOLS = ("m", "g", "Ix", "Iy", "Iz", "Jr", "b", "l", "d", "K1", "K2", "K3", "K4", "K5", "K6",
           "rotor_clip", "ground", "dt", "h_max", "controller", "fix_margin",
           "cz", "cpsi", "eps1", "eps2", "eps3", "eps4", "eta1", "eta2", "eta3", "eta4",
           "phi1", "phi2", "phi3", "phi4", "k1", "k2", "k5", "k6", "c3", "c4", "c7", "c8", "tilt_max",
           "filter", "okf_b", "q_pos", "q_ang", "r_pos", "r_ang",
           "ad_win_q", "ad_win_r", "ad_jump", "ad_gate", "ad_nis_high", "ad_rate", "ad_q_min", "ad_q_max",
           "ad_r_min_pos", "ad_r_min_ang", "ad_r_max", "ad_drift", "ad_short_n", "ad_q_wide", "ad_p_floor")
"""Every parameter the kernels read: the cache key is their values, in this order."""
_key = operator.itemgetter(*SYMBOLS)
_CACHE_SIZE = 8
_cache: dict[tuple, np.ndarray] = {}
_last: list = [None, None]
"""The last (key, packed array): one tuple comparison per period in the usual case."""


def substeps(period: float, h_max: float) -> int:
    """n = ceil(period / h_max) equal RK4 steps per control period (as plant.rk4)."""
    return max(1, int(np.ceil(period / h_max - 1e-9)))


def pack(p: Mapping[str, float]) -> np.ndarray:
    """The packed parameter array for the kernels (read-only), built from the mapping p."""
    c = np.zeros(k.N_PACKED)
    T = p["dt"]
    m, Ix, Iy, Iz = p["m"], p["Ix"], p["Iy"], p["Iz"]
    c[[k.M, k.G, k.IX, k.IY, k.IZ, k.JR, k.B, k.L, k.D]] = [m, p["g"], Ix, Iy, Iz, p["Jr"], p["b"], p["l"], p["d"]]
    c[[k.K1_M, k.K2_M, k.K3_M]] = [p["K1"] / m, p["K2"] / m, p["K3"] / m]
    c[[k.K4_IX, k.K5_IY, k.K6_IZ]] = [p["K4"] / Ix, p["K5"] / Iy, p["K6"] / Iz]
    c[[k.A_X, k.A_Y, k.A_Z]] = [(Iy - Iz) / Ix, (Iz - Ix) / Iy, (Ix - Iy) / Iz]
    c[[k.JR_IX, k.JR_IY]] = [p["Jr"] / Ix, p["Jr"] / Iy]
    c[[k.K3, k.K4, k.K5, k.K6]] = [p["K3"], p["K4"], p["K5"], p["K6"]]
    n = substeps(T, p["h_max"])
    c[[k.ROTOR_CLIP, k.GROUND, k.PERIOD, k.H_STEP, k.N_STEPS]] = [
        float(bool(p["rotor_clip"])), float(bool(p["ground"])), T, T / n, n]
    fixed = bool(p["controller"])
    eta3, w3, eta4, w4 = p["eta3"], p["phi3"], p["eta4"], p["phi4"]
    if fixed:
        eta3, w3 = smc.attitude_gains(p, T, p["c3"], p["c4"], p["eps3"], eta3, w3)
        eta4, w4 = smc.attitude_gains(p, T, p["c7"], p["c8"], p["eps4"], eta4, w4)
    c[k.FIXED] = float(fixed)
    names = {k.CZ: "cz", k.CPSI: "cpsi", k.EPS1: "eps1", k.EPS2: "eps2", k.EPS3: "eps3", k.EPS4: "eps4",
             k.ETA1: "eta1", k.ETA2: "eta2", k.W1: "phi1", k.W2: "phi2", k.SK1: "k1", k.SK2: "k2",
             k.SK5: "k5", k.SK6: "k6", k.C3: "c3", k.C4: "c4", k.C7: "c7", k.C8: "c8", k.TILT_MAX: "tilt_max"}
    for index, symbol in names.items():
        c[index] = p[symbol]
    c[[k.ETA3, k.W3, k.ETA4, k.W4]] = [eta3, w3, eta4, w4]
    model = okf.model_from_params(p, T)
    c[k.B_POS] = model.b_pos
    c[k.Q0:k.Q0 + 6] = model.Q
    c[k.R0:k.R0 + 6] = model.R
    c[k.AD_ON:k.AD_FLOOR + 1] = [float(v) for v in okf.adapt_settings(p, T)]
    c.flags.writeable = False
    return c


def packed(p: Mapping[str, float]) -> np.ndarray:
    """pack(p), built only when a parameter the kernels read has changed since it was last built."""
    key = _key(p)
    if key == _last[0]:
        return _last[1]
    c = _cache.get(key)
    if c is None:
        if len(_cache) >= _CACHE_SIZE:
            _cache.pop(next(iter(_cache)))
        c = _cache[key] = pack(p)
    _last[0], _last[1] = key, c
    return c


def invalidate() -> None:
    """Forget every packed array (the next period rebuilds from the mapping)."""
    _cache.clear()
    _last[0] = _last[1] = None


def noise_on(t: float, start_s: float) -> float:
    """1.0 once the noise is on at simulated time t (s), else 0.0 (sensors: `* (t >= start)`)."""
    return 1.0 if t >= start_s else 0.0

