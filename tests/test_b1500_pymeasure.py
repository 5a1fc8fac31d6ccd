"""A second real client: PyMeasure's AgilentB1500 driver (from PyPI) reads a spot current
from the simulated B1500A in FMT 21 — it slices the data by fixed width (19 bytes per item:
3-digit status, channel, type, 13-digit value, separator), so the framing must be exact."""

from __future__ import annotations

import pytest

# pymeasure is in the dev extra: a missing install fails here instead of skipping.
from pymeasure.instruments.agilent import AgilentB1500

from neuroflow_hil.backends.sim import SimChip
from neuroflow_hil.instruments.b1500.driver import B1500
from neuroflow_hil.instruments.b1500.server import B1500Server
from neuroflow_hil.instruments.b1500.simulator import SimulatedB1500


@pytest.mark.parametrize("compliance_a, status", [(1e-3, "000"), (1e-9, "008")])
def test_pymeasure_reads_a_spot_current_in_fmt21(compliance_a, status):
    sim = SimulatedB1500(SimChip("sim://?rows=1&cols=1", rows=1, cols=1, seed=2))
    with B1500Server(sim) as srv:
        spa = AgilentB1500(srv.resource, visa_library="@py", timeout=5000)
        try:
            assert spa.id.startswith("Agilent Technologies,B1500A")
            spa.initialize_all_smus()
            spa.data_format(21, mode=0)
            spa.smu2.enable()
            spa.smu2.force("Voltage", "Auto Ranging", 1.0, compliance_a)
            spa.meas_mode("SPOT", spa.smu2)
            spa.send_trigger()
            ((got_status, channel, name, value),) = spa.read_channels(1)
        finally:
            spa.adapter.close()
        assert (got_status, channel, name) == (status, "SMU2", "Current Measurement (A)")
        assert "MM 1, 2" in sim.commands and "XE" in sim.commands and not sim.errors
        ours = B1500.open(srv.resource)
        try:
            ours.setup(21)
            assert ours.spot_current(2).value == pytest.approx(value, rel=0.2)
        finally:
            ours.close()
    if status == "008":
        assert value == pytest.approx(compliance_a)
