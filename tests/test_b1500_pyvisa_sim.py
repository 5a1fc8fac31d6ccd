"""Command grammar against pyvisa-sim: the bundled YAML accepts exactly the FLEX strings the
`visa://` backend sends, so any change to a command's spelling fails here."""

from __future__ import annotations

from importlib.resources import files

import numpy as np
import pytest
import yaml

from neuroflow_hil import LimitError, open_chip
from neuroflow_hil.instruments.b1500.driver import B1500, SIM_YAML, InstrumentError

URL = "visa://GPIB0::17::INSTR@sim"
# QCoDeS ships its own pyvisa-sim description of a B1500 inside the package.
PEER_YAML = files("qcodes.instrument.sims") / "keysight_b1500.yaml"


def test_open_read_pulse_sweep_wait_close():
    with open_chip(URL) as chip:
        info = chip.info
        assert info.backend == "visa" and info.serial == "SIMYAML"
        assert info.extra["modules"] == {"1": "B1517A", "2": "B1517A"}
        assert info.extra["wiring"]["spgu"] == 0  # no SPGU installed: SMU pulses
        np.testing.assert_allclose(chip.read_currents(vds_v=1.0), [[1.23456e-7]])
        chip.apply_pulses([[-10.0]], 1e-3)
        np.testing.assert_allclose(chip.sweep_transfer((0, 0), [2.0], 1.0, 1e-3), [1e-13])
        chip.wait(1.0)


def test_unknown_spelling_is_reported_by_errx():
    with open_chip(URL) as chip, pytest.raises(
        InstrumentError, match=r"error 100 after 'DV 2,0,0.5,0.001'"
    ):
        chip.read_currents(vds_v=0.5)  # not a string the grammar file knows


def test_driver_checks_errors_after_every_command():
    b = B1500.open("GPIB0::17::INSTR", "@sim")
    b.write("*RST")
    with pytest.raises(InstrumentError):
        b.write("RST")
    b.close()


def test_grammar_file_follows_the_qcodes_peer_layout():
    ours = yaml.safe_load(SIM_YAML.read_text())
    assert ours["spec"] == "1.1"
    dev = ours["devices"]["B1500A"]
    assert dev["eom"]["GPIB INSTR"] == {"q": "\r\n", "r": "\r\n"}
    assert dev["error"]["error_queue"][0]["default"] == '+0,"No Error."'
    # The peer's error-queue reply and terminators are the same as ours.
    assert PEER_YAML.is_file(), f"QCoDeS peer sim file missing: {PEER_YAML}"
    peer = yaml.safe_load(PEER_YAML.read_text())["devices"]["KeysightB1500"]
    assert peer["error"]["error_queue"][0]["default"] == '+0,"No Error."'
    assert peer["eom"] == dev["eom"]


def test_driver_reads_the_qcodes_peer_sim_file():
    """Our driver against QCoDeS's own pyvisa-sim description of a B1500."""
    b = B1500.open("GPIB::1::INSTR", f"{PEER_YAML}@sim")
    try:
        assert b.identity.startswith("Agilent Technologies,B1500A")
        assert b.modules == {1: "B1511B", 2: "B1517A", 3: "B1520A", 4: "B1511B", 5: "B1517A",
                             6: "B1530A"}
        (reading,) = b.read_data("TI 1,-16")  # FMT 1: status N, channel A, current
        assert (reading.value, reading.status, reading.channel, reading.kind) == (0.0, 0, 1, "I")
        with pytest.raises(LimitError, match="B1520A"):
            b.module(3)  # a CMU: no SMU limits known here, so nothing is sent to it
    finally:
        b.close()
