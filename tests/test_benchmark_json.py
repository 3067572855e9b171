"""``python -m benchmarks --json`` writes the printed figures machine-readably (issue 14)."""

from benchmarks.__main__ import machine, parse_figure


def test_figure_lines_parse_to_value_unit_and_note():
    assert parse_figure("decode_clean: 348000 packets/s (1240x wire limit)") == (
        "decode_clean", {"value": 348000.0, "unit": "packets/s", "note": "(1240x wire limit)"})
    assert parse_figure("lockstep_rtf_client: 350 x") == (
        "lockstep_rtf_client", {"value": 350.0, "unit": "x", "note": ""})
    assert parse_figure("late: -1.5e-3 s") == ("late", {"value": -0.0015, "unit": "s", "note": ""})
    assert parse_figure("sim_ratio: no ratio was possible: no AMRISim here") is None
    assert parse_figure("## bench_codec") is None


def test_machine_names_cores_and_cpu_model():
    m = machine()
    assert isinstance(m["cores"], int) and m["cores"] >= 1
    assert "cpu_model" in m and "python" in m
