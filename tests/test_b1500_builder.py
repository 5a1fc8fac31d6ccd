"""The FLEX command builder and the data-format parser, as plain strings."""

from __future__ import annotations

import pytest

from neuroflow_hil.driver.errors import LimitError
from neuroflow_hil.instruments.b1500 import commands as c
from neuroflow_hil.instruments.b1500 import data as d


@pytest.mark.parametrize(
    "built, expected",
    [
        (c.reset(), "*RST"),
        (c.idn_query(), "*IDN?"),
        (c.module_query(), "UNT? 0"),
        (c.learn_query(33), "*LRN? 33"),
        (c.error_query(), "ERRX?"),
        (c.connect(), "CN"),
        (c.connect([1, 2, 501]), "CN 1,2,501"),
        (c.disconnect([2]), "CL 2"),
        (c.disconnect(), "CL"),
        (c.zero_all(), "DZ"),
        (c.pause(655.35), "PA 655.35"),
        (c.data_format(c.OutputFormat.ASCII13_HEADER), "FMT 21,0"),
        (c.data_format(1, 1), "FMT 1,1"),
        (c.adc_select(2, c.AdcType.HIGH_RESOLUTION), "AAD 2,1"),
        (c.adc_integration(c.AdcType.HIGH_SPEED, c.AdcMode.PLC, 2), "AIT 0,2,2"),
        (c.adc_integration(1, 0), "AIT 1,0"),
        (c.averaging(10), "AV 10,0"),
        (c.current_range(2, c.IRange.NA1), "RI 2,11"),
        (c.current_range(2, -c.IRange.UA100), "RI 2,-16"),
        (c.voltage_range(1, c.VRange.V20), "RV 1,200"),
        (c.series_resistor(1, True), "SSR 1,1"),
        (c.force_voltage(1, -7.5), "DV 1,0,-7.5"),
        (c.force_voltage(2, 1.0, 1e-3), "DV 2,0,1,0.001"),
        (c.force_voltage(2, 0.1, 1e-5, c.VRange.V2, 1, c.IRange.UA10), "DV 2,20,0.1,1E-05,1,15"),
        (c.force_current(3, 1e-6, 2.0), "DI 3,0,1E-06,2"),
        (c.measure_current(2), "TI 2"),
        (c.measure_current(2, -c.IRange.UA1), "TI 2,-14"),
        (c.measure_voltage(1, 0), "TV 1,0"),
        (c.measure_mode(c.MeasureMode.STAIRCASE_SWEEP, [2]), "MM 2,2"),
        (c.measure_mode(1, [1, 2]), "MM 1,1,2"),
        (c.measure_operation(2, c.SmuOperation.CURRENT), "CMM 2,1"),
        (c.execute(), "XE"),
        (c.sweep_voltage(1, c.SweepMode.LINEAR_DOUBLE, -10, 10, 201, 1e-3), "WV 1,3,0,-10,10,201,0.001"),
        (c.sweep_voltage(1, 1, 0, 5, 11), "WV 1,1,0,0,5,11"),
        (c.sweep_timing(0.1, 5e-3), "WT 0.1,0.005,0,0,0"),
        (c.sweep_control(True, 2), "WM 2,2"),
        (c.sweep_control(False), "WM 1,1"),
        (c.pulse_timing(0, 1e-3, 0.01), "PT 0,0.001,0.01"),
        (c.pulse_voltage(1, 0, -15, 1e-3), "PV 1,0,0,-15,0.001"),
        (c.spgu_operation(), "SIM 0"),
        (c.spgu_output_mode(501, c.SpguMode.TWO_LEVEL), "SPM 501,1"),
        (c.spgu_timing(501, 1, 0, 1e-4), "SPT 501,1,0,0.0001,2E-08,2E-08"),
        (c.spgu_levels(501, 1, 0, -15), "SPV 501,1,0,-15"),
        (c.spgu_period(1.01e-4), "SPPER 0.000101"),
        (c.spgu_run_mode(c.SpguRunMode.COUNT, 16), "SPRM 1,16"),
        (c.spgu_run_mode(0), "SPRM 0"),
        (c.spgu_apply([501, 502]), "SPUPD 501,502"),
        (c.spgu_run(), "SRP"),
        (c.spgu_stop(), "SPP"),
        (c.spgu_busy_query(), "SPST?"),
    ],
)
def test_command_strings(built: str, expected: str) -> None:
    assert built == expected


@pytest.mark.parametrize(
    "call",
    [
        lambda: c.force_voltage(0, 1.0),  # no slot 0
        lambda: c.force_voltage(11, 1.0),
        lambda: c.force_voltage(1, float("nan")),
        lambda: c.force_voltage(1, 1.0, polarity=1),  # polarity without compliance
        lambda: c.force_voltage(1, 1.0, v_range=7),  # not a range code
        lambda: c.connect([1, 1]),
        lambda: c.connect([503]),  # SPGU outputs are 1 and 2
        lambda: c.data_format(3),  # binary formats are not parsed here
        lambda: c.sweep_voltage(1, 1, 0, 1, 0),
        lambda: c.sweep_voltage(1, 9, 0, 1, 10),
        lambda: c.sweep_timing(-1, 0),
        lambda: c.pulse_timing(0, 1e-4),  # SMU pulses need >= 0.5 ms
        lambda: c.pulse_timing(0, 1e-2, 5e-3),  # period below width
        lambda: c.spgu_levels(501, 1, 0, -41),
        lambda: c.spgu_timing(501, 3, 0, 1e-6),
        lambda: c.spgu_run_mode(1, 0),
        lambda: c.pause(700),
        lambda: c.averaging(0),
        lambda: c.module_query(2),
        lambda: c.measure_mode(7, [1]),
    ],
)
def test_invalid_arguments_refused(call) -> None:
    with pytest.raises(LimitError):
        call()


def test_numbers_are_deterministic() -> None:
    assert c.num(0.0) == "0"
    assert c.num(-0.0) == "0"
    assert c.num(1e-3) == "0.001"
    assert c.num(123456789) == "1.23457E+08"
    assert c.num(-7.5) == "-7.5"


# ----- data output --------------------------------------------------------------------------


def test_parse_fmt1_with_compliance_status() -> None:
    got = d.parse("NBI+123.456E-09,CBI+001.000E-03,TAI-000.012E-12", 1)
    assert [r.channel for r in got] == [2, 2, 1]
    assert got[0].value == pytest.approx(123.456e-9)
    assert not got[0].compliance and got[1].compliance
    assert got[2].status == 4 and got[2].value == pytest.approx(-12e-15)
    assert {r.kind for r in got} == {"I"}


def test_parse_fmt21_status_bits() -> None:
    got = d.parse("000BI+1.234567E-09,008BI+1.000000E-03,001BI+1.999990E+101", 21)
    assert got[0].value == pytest.approx(1.234567e-9) and got[0].status == 0
    assert got[1].compliance
    assert not got[2].valid


def test_parse_headerless_formats() -> None:
    assert [r.value for r in d.parse("+1.000000E-06,-2.500000E+00", 22)] == [1e-6, -2.5]
    assert d.parse("+010.000E-03", 2)[0].value == pytest.approx(0.01)


@pytest.mark.parametrize("raw, fmt", [("NBI+1.0E-09", 21), ("XYZ", 1), ("+1.0E-3", 9)])
def test_parse_rejects_wrong_format(raw: str, fmt: int) -> None:
    with pytest.raises(d.DataFormatError):
        d.parse(raw, fmt)


@pytest.mark.parametrize("fmt", [1, 2, 21, 22])
@pytest.mark.parametrize("value", [0.0, 1e-15, -3.21e-9, 9.99999e-4, 1e-3, 42.0, -1e-12])
def test_format_then_parse_round_trip(fmt: int, value: float) -> None:
    text = d.format_item(d.Reading(value, 8, 2, "I"), fmt)
    width = {1: 15, 2: 12, 21: 18, 22: 13}[fmt]
    assert len(text) == width, text
    (back,) = d.parse(text, fmt)
    assert back.value == pytest.approx(value, rel=1e-5 if fmt in (1, 2) else 1e-6, abs=1e-18)
    if fmt in (1, 21):
        assert back.compliance and back.channel == 2 and back.kind == "I"
