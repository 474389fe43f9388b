"""The single parameter declaration: ranges, overrides, and the generated docs/params.md."""

from pathlib import Path

import pytest

from sitl import params

DOC = Path(__file__).resolve().parents[1] / "docs" / "params.md"


def test_generated_doc_is_up_to_date():
    """Regenerate with: python -m sitl.params > docs/params.md"""
    assert DOC.read_text() == params.markdown_table()


def test_defaults_are_inside_their_declared_ranges_and_names_fit_mavlink():
    for p in params.PARAMS:
        assert p.check(p.value) == p.value
        assert 0 < len(p.mav_name) <= 16 and p.mav_name == p.mav_name.upper()


def test_tables_1_and_2_as_printed():
    d = params.defaults()
    assert (d["m"], d["l"], d["Ix"], d["Iz"], d["Jr"], d["b"], d["d"], d["g"]) == (2, 0.2, 1.2, 2.2, 0.2, 5, 2, 9.8)
    assert (d["cz"], d["eps1"], d["eta1"], d["k1"], d["k2"], d["c4"], d["eps3"], d["eta3"]) == (1, 0.8, 2, 11, 6, 6, 0.5, 5)


@pytest.mark.parametrize("key,value,message", [
    ("QUAD_M", -1.0, "QUAD_M: -1 is outside [0.1, 50]"),
    ("m", float("nan"), "QUAD_M: nan is not a finite number"),
    ("SMC_FORM", "sideways", "SMC_FORM: 'sideways' is not one of paper, fixed"),
    ("SMC_FORM", 0.5, "SMC_FORM: 0.5 is not a whole number"),
    ("NOPE", 1.0, "unknown parameter 'NOPE'"),
    ("QUAD_M", "heavy", "QUAD_M: 'heavy' is not a number"),
])
def test_bad_overrides_name_the_parameter_and_range(key, value, message):
    with pytest.raises(ValueError, match="^" + message.replace("[", r"\[").replace("]", r"\]") + "$"):
        params.with_overrides(params.defaults(), {key: value})


def test_overrides_by_symbol_mav_name_and_choice(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text('QUAD_M = 2.5\n[smc]\ncontroller = "paper"\neta3 = 4\n')
    p = params.with_overrides(params.defaults(), params.load_overrides(cfg))
    assert (p["m"], p["controller"], p["eta3"]) == (2.5, 0.0, 4.0)
