"""The component metadata files QGroundControl reads, generated from sitl.params (never by hand).

Two files, as PX4 builds them (src/lib/component_information): the general file names the
parameter file with its URI and CRC, and the parameter file describes every parameter the vehicle
has (PX4-named ones with sitl-quad's defaults, as PARAM_VALUE sends them):

- ``etc/extras/component_general.json.xz``: ``{"version": 1, "metadataTypes": [{"type": 1, "uri":
  "mftp://etc/extras/parameters.json.xz", "fileCrc": ...}]}``; COMPONENT_METADATA carries the CRC of
  this file uncompressed (sitl.mav.compinfo);
- ``etc/extras/parameters.json.xz``: ``{"version": 1, "parameters": [...]}``; its ``fileCrc`` is the
  CRC of the compressed bytes, as PX4 computes it.

CRCs are MAVLink's CRC32 (reflected 0xEDB88320, initial value 0, no final xor: PX4's
generate_crc.py); compression is xz (Python's lzma, LZMA2 at preset 9 with a 1 MiB dictionary,
where PX4 leaves preset 9's 64 MiB: the same bytes for files this small, without the encoder's
~700 MB). The same declarations give the same bytes, so QGroundControl's cache (keyed by CRC)
changes exactly when the content does. ``python -m sitl.mav.metadata > docs/parameters.json``
writes the parameter file uncompressed; tests/test_metadata.py fails when that copy is stale.
"""

from __future__ import annotations

import functools
import json
import lzma
import math
import sys
import zlib
from typing import NamedTuple

import numpy as np

from sitl import params

EXTRAS = "etc/extras"
GENERAL_PATH = f"{EXTRAS}/component_general.json.xz"
PARAMETERS_PATH = f"{EXTRAS}/parameters.json.xz"
SCHEME = "mftp://"
GENERAL_URI = SCHEME + GENERAL_PATH
PARAMETERS_URI = SCHEME + PARAMETERS_PATH
COMP_METADATA_TYPE_PARAMETER = 1
XZ_FILTERS = [{"id": lzma.FILTER_LZMA2, "preset": 9, "dict_size": 1 << 20}]
SHORT_DESC_CHARS = 80
"""QGroundControl shows shortDesc in its parameter list: longer docs are cut there (whole in longDesc)."""
SIGNIFICANT_DIGITS = 4
"""decimalPlaces shows a Float's default to this many significant digits (trailing zeros dropped)."""
MIN_FLOAT_DECIMALS = 2
PAPER = "Optimal Kalman Filter for state estimation of a quadrotor UAV"

PX4_GROUPS = (
    ("MPC_", "Multicopter Position Control"),
    ("COM_", "Commander"),
    ("NAV_DLL_", "Commander"),
    ("NAV_", "Mission"),
    ("MIS_", "Mission"),
    ("RTL_", "Return Mode"),
    ("BAT", "Battery Calibration"),
    ("GF_", "Geofence"),
    ("SDLOG_", "SD Logging"),
)
"""Groups of the PX4-named parameters, by name prefix (first match), as PX4's own metadata groups them."""
OWN_GROUPS = (
    ("QUAD_", "Quadrotor plant"),
    ("SMC_", "Sliding-mode controller"),
    ("OKF_AD_", "Adaptive Kalman filter"),
    ("OKF_", "Kalman filter"),
    ("SIM_NOISE_", "Sensor noise"),
    ("SIM_BAT_", "Battery model"),
    ("SIM_ROTOR_", "Battery model"),
    ("SIM_", "Simulation"),
)
"""Groups of sitl-quad's own parameters, by name prefix (first match)."""
PX4_CATEGORY = "Standard"
OWN_CATEGORY = "sitl-quad"


class Metadata(NamedTuple):
    """What the vehicle serves: the files by FTP path, and the CRC of the uncompressed general file."""

    files: dict[str, bytes]
    general_crc: int
    general_json: bytes
    parameters_json: bytes


def crc32(data: bytes) -> int:
    """MAVLink's CRC32 of data (PX4's crc32part from 0): zlib's CRC-32 without its pre- and post-inversion."""
    return zlib.crc32(data, 0xFFFFFFFF) ^ 0xFFFFFFFF


def xz(data: bytes) -> bytes:
    return lzma.compress(data, format=lzma.FORMAT_XZ, filters=XZ_FILTERS)


def wire_number(p: params.Param, value: float) -> int | float:
    """value as PARAM_VALUE carries it: an int for Int32, else the float32 (its shortest repr)."""
    if p.integer:
        return int(value)
    return float(str(np.float32(value)))


def decimal_places(value: float) -> int:
    """Decimals that show value to SIGNIFICANT_DIGITS significant digits, trailing zeros dropped,
    at least MIN_FLOAT_DECIMALS (0.003 -> 3, 0.1^2 / 3 -> 6, 2.236 -> 3, 9.8 -> 2)."""
    if value == 0.0 or not math.isfinite(value):
        return MIN_FLOAT_DECIMALS
    most = max(0, SIGNIFICANT_DIGITS - 1 - math.floor(math.log10(abs(value))))
    shown = round(value, most)
    places = most
    while places > 0 and round(value, places - 1) == shown:
        places -= 1
    return max(places, MIN_FLOAT_DECIMALS)


def group_of(p: params.Param) -> tuple[str, str]:
    """(category, group) of p: PX4's for a PX4-named parameter, sitl-quad's own otherwise."""
    table, category = (PX4_GROUPS, PX4_CATEGORY) if p.ref == "PX4" else (OWN_GROUPS, OWN_CATEGORY)
    for prefix, group in table:
        if p.mav_name.startswith(prefix):
            return category, group
    raise ValueError(f"{p.mav_name}: no metadata group for this name (sitl/mav/metadata.py)")


def short_description(p: params.Param) -> str:
    """The doc, cut at a word to SHORT_DESC_CHARS; an option whose doc explains its choices one by one
    ("paper: ...; tuned: ...") names them instead."""
    if p.choices and p.doc.startswith(f"{p.choices[0]}:"):
        return "Option: " + " / ".join(p.choices) + " (see the description)"
    doc = p.doc[0].upper() + p.doc[1:]
    if len(doc) <= SHORT_DESC_CHARS:
        return doc
    return doc[:SHORT_DESC_CHARS - 3].rsplit(" ", 1)[0] + "..."


def source_note(p: params.Param) -> str:
    if p.ref.startswith(("Table", "Eq.", "Sec.")):
        return f"Paper ({PAPER}): {p.ref}."
    if p.ref == "docs/paper.md":
        return "Not in the paper: sitl-quad's addition, explained in docs/paper.md."
    if p.ref == "PX4":
        return "PX4's name and meaning; the default is sitl-quad's."
    return "sitl-quad's own (not in the paper)."


APPLIES_NOTE = {
    params.Applies.LIVE: "",
    params.Applies.REBOOT: "Takes effect after a reboot (MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN).",
    params.Applies.START: "Takes effect at the next start of sitl-quad (a reboot command does not apply it).",
}


def long_description(p: params.Param) -> str:
    parts = [p.doc[0].upper() + p.doc[1:] + ".", source_note(p)]
    if APPLIES_NOTE[p.applies]:
        parts.append(APPLIES_NOTE[p.applies])
    parts.append(f"Symbol in sitl-quad's numerics: {p.symbol}.")
    return " ".join(parts)


def parameter_entry(p: params.Param, default: float) -> dict:
    """One entry of the parameter file, in the keys QGroundControl's FactMetaData reads; default:
    the value sitl-quad starts with (params.vehicle_defaults)."""
    category, group = group_of(p)
    entry: dict = {"name": p.mav_name, "type": "Int32" if p.integer else "Float",
                   "default": wire_number(p, default), "min": wire_number(p, p.low), "max": wire_number(p, p.high)}
    if p.unit not in ("", "-"):
        entry["units"] = p.unit
    if not p.integer:
        entry["decimalPlaces"] = decimal_places(wire_number(p, default))
    entry.update(group=group, category=category, shortDesc=short_description(p), longDesc=long_description(p))
    if p.choices:
        entry["values"] = [{"value": i, "description": name} for i, name in enumerate(p.choices)]
    entry["rebootRequired"] = p.applies is not params.Applies.LIVE
    return entry


def parameters_json() -> bytes:
    """The parameter file, uncompressed: every declared parameter, in the vehicle's index order,
    with sitl-quad's start values as defaults (PX4-named ones too: ours, not PX4's)."""
    start = params.vehicle_defaults()
    doc = {"version": 1, "parameters": [parameter_entry(p, start[p.symbol]) for p in params.PARAMS]}
    return (json.dumps(doc, indent=1, ensure_ascii=True) + "\n").encode("ascii")


def general_json(parameters_xz: bytes) -> bytes:
    """The general file, uncompressed (compact, as PX4's json.dump writes it)."""
    doc = {"version": 1, "metadataTypes": [{"type": COMP_METADATA_TYPE_PARAMETER, "uri": PARAMETERS_URI,
                                            "fileCrc": crc32(parameters_xz)}]}
    return json.dumps(doc).encode("ascii")


@functools.cache
def build() -> Metadata:
    """The files (built once per process: the declarations do not change while it runs)."""
    param_json = parameters_json()
    param_xz = xz(param_json)
    general = general_json(param_xz)
    return Metadata({GENERAL_PATH: xz(general), PARAMETERS_PATH: param_xz}, crc32(general), general, param_json)


if __name__ == "__main__":
    sys.stdout.write(parameters_json().decode("ascii"))
