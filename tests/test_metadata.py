"""The component metadata files: generated from sitl.params, in the keys and types QGroundControl
reads, with MAVLink's CRC32 where PX4 puts it; docs/parameters.json is not stale."""

import json
import lzma
import math
from pathlib import Path

import numpy as np
import pytest

from sitl import params
from sitl.mav import metadata

DOC = Path(__file__).resolve().parents[1] / "docs" / "parameters.json"


def _mavlink_crc32(data: bytes) -> int:
    """PX4's generate_crc.py, written out: table of 0xEDB88320, initial value 0, no final xor."""
    table = []
    for i in range(256):
        k = i
        for _ in range(8):
            k = (k >> 1) ^ 0xEDB88320 if k & 1 else k >> 1
        table.append(k)
    crc = 0
    for b in data:
        crc = (crc >> 8) ^ table[(crc & 0xFF) ^ b]
    return crc


@pytest.mark.parametrize("data", [b"", b"a", b"123456789", bytes(range(256)) * 3])
def test_crc32_is_mavlinks(data):
    assert metadata.crc32(data) == _mavlink_crc32(data)


def test_committed_parameter_file_is_not_stale():
    """Regenerate with: python -m sitl.mav.metadata > docs/parameters.json"""
    assert DOC.read_bytes() == metadata.parameters_json()


def test_files_decompress_and_name_each_other_with_their_crcs():
    m = metadata.build()
    assert set(m.files) == {metadata.GENERAL_PATH, metadata.PARAMETERS_PATH}
    general = lzma.decompress(m.files[metadata.GENERAL_PATH])
    assert general == m.general_json and m.general_crc == metadata.crc32(general)
    doc = json.loads(general)
    assert doc["version"] == 1
    [entry] = doc["metadataTypes"]
    assert entry == {"type": 1, "uri": "mftp://etc/extras/parameters.json.xz",
                     "fileCrc": metadata.crc32(m.files[metadata.PARAMETERS_PATH])}
    assert lzma.decompress(m.files[metadata.PARAMETERS_PATH]) == m.parameters_json
    assert metadata.GENERAL_URI == "mftp://etc/extras/component_general.json.xz"


def test_the_same_declarations_give_the_same_bytes_and_a_change_changes_the_crc(monkeypatch):
    first = metadata.parameters_json()
    assert metadata.parameters_json() == first
    assert metadata.xz(first) == metadata.xz(first)
    changed = params.PARAMS[0].__class__(**{**params.PARAMS[0].__dict__, "value": 2.5})
    monkeypatch.setattr(params, "PARAMS", (changed,) + params.PARAMS[1:])
    other = metadata.parameters_json()
    assert other != first
    assert metadata.crc32(metadata.xz(other)) != metadata.crc32(metadata.xz(first))


def _entries():
    return {e["name"]: e for e in json.loads(metadata.parameters_json())["parameters"]}


def test_every_parameter_is_described_as_declared():
    entries = _entries()
    start = params.vehicle_defaults()
    assert list(entries) == [p.mav_name for p in params.PARAMS]
    assert entries["QUAD_GROUND"]["default"] == 1  # sitl-quad stands on the ground plane (params.VEHICLE_START)
    for p in params.PARAMS:
        e = entries[p.mav_name]
        assert e["type"] == ("Int32" if p.integer else "Float")
        for key, value in (("default", start[p.symbol]), ("min", p.low), ("max", p.high)):
            if p.integer:
                assert e[key] == int(value) and isinstance(e[key], int), (p.mav_name, key)
            else:
                assert np.float32(e[key]) == np.float32(value), (p.mav_name, key)
        assert e.get("units", "-") == (p.unit or "-")
        assert e["rebootRequired"] is (p.applies is not params.Applies.LIVE)
        assert e["shortDesc"] and len(e["shortDesc"]) <= metadata.SHORT_DESC_CHARS
        assert p.doc[1:] in e["longDesc"] and f"Symbol in sitl-quad's numerics: {p.symbol}." in e["longDesc"]
        if p.ref.startswith(("Table", "Eq.", "Sec.")):
            assert f": {p.ref}." in e["longDesc"]
        if p.choices:
            assert e["values"] == [{"value": i, "description": c} for i, c in enumerate(p.choices)]
        else:
            assert "values" not in e
        assert e["group"] not in ("", "Misc") and e["category"] in ("Standard", "sitl-quad")
        assert e["category"] == ("Standard" if p.ref == "PX4" else "sitl-quad")


def test_a_floats_decimal_places_show_its_default():
    for name, e in _entries().items():
        if e["type"] != "Float":
            assert "decimalPlaces" not in e
            continue
        shown = round(e["default"], e["decimalPlaces"])
        assert shown != 0.0 or e["default"] == 0.0, f"{name}: {e['default']} displays as 0"
        if e["default"]:
            assert abs(shown - e["default"]) <= 5e-4 * abs(e["default"]), (name, e["default"], e["decimalPlaces"])
    assert _entries()["OKF_Q_POS"]["decimalPlaces"] == 3  # 0.003


@pytest.mark.parametrize("value,places", [(0.003, 3), (0.1 ** 2 / 3, 6), (2.236, 3), (9.8, 2), (5000.0, 2),
                                          (0.0, 2), (1e-6, 6), (3.3333334e-05, 8), (0.35, 2)])
def test_decimal_places(value, places):
    assert metadata.decimal_places(value) == places


def test_float_numbers_are_the_float32_the_wire_carries_in_their_shortest_form():
    for p in params.PARAMS:
        if not p.integer:
            v = metadata.wire_number(p, p.value)
            assert np.float32(v) == np.float32(p.value) and math.isfinite(v)
            assert len(repr(v)) <= 16, repr(v)
