"""A real client check: QCoDeS's own B1500 driver (from PyPI) talks to the simulated B1500A
over TCP through pyvisa-py — evidence that the simulator speaks the FLEX QCoDeS sends
(UNT?, *IDN?, ERRX? after every write, *LRN?, DV/TI, WV/WT/WM, MM, FMT, XE)."""

from __future__ import annotations

import itertools
from collections.abc import Iterator

import numpy as np
import pytest

# qcodes is in the dev extra: a missing install fails here instead of skipping.
from qcodes.instrument_drivers.Keysight import keysightb1500  # noqa: E402
from qcodes.instrument_drivers.Keysight.keysightb1500 import constants  # noqa: E402

from neuroflow_hil.backends.sim import SimChip
from neuroflow_hil.instruments.b1500.driver import B1500
from neuroflow_hil.instruments.b1500.server import B1500Server
from neuroflow_hil.instruments.b1500.simulator import SimulatedB1500

# QCoDeS supports the SMU/CMU/WGFMU modules; the SPGU (B1525A) is left out of this mainframe.
MODULES = ("B1517A", "B1517A", "B1511B", "B1511B")
_names = itertools.count()


@pytest.fixture()
def spa() -> Iterator[tuple[object, SimulatedB1500, str]]:
    chip = SimChip("sim://?rows=1&cols=1", rows=1, cols=1, seed=11)
    sim = SimulatedB1500(chip, modules=MODULES, spgu=None)
    with B1500Server(sim) as srv:
        inst = keysightb1500.KeysightB1500(f"spa{next(_names)}", srv.resource, visalib="@py")
        try:
            yield inst, sim, srv.resource
        finally:
            inst.close()


def test_qcodes_finds_modules_and_identity(spa):
    inst, sim, _ = spa
    idn = inst.get_idn()
    assert idn["model"] == "B1500A" and idn["vendor"] == "Agilent Technologies"
    assert sorted(m.short_name for m in inst.by_kind[constants.ModuleKind.SMU]) == [
        "smu1", "smu2", "smu3", "smu4",
    ]
    assert sim.commands[0] == "UNT? 0"
    assert not sim.errors


def test_qcodes_reads_a_spot_current(spa):
    inst, sim, resource = spa
    inst.smu1.enable_outputs()
    inst.smu2.enable_outputs()
    inst.smu2.source_config(constants.VOutputRange.AUTO, compliance=1e-3)
    inst.smu2.voltage(1.0)
    current = inst.smu2.current()
    assert inst.smu2.current.measurement_status == constants.MeasurementStatus.N
    assert 1e-12 < current < 1e-3
    assert "TI 2" in sim.commands and "DV 2,0,1.0,0.001" in sim.commands
    # our own driver, on the same instrument and bias, reads the same current within noise
    ours = B1500.open(resource)
    try:
        ours.setup(21)
        assert ours.spot_current(2).value == pytest.approx(current, rel=0.2)
    finally:
        ours.close()
    assert not sim.errors


def test_qcodes_sees_compliance(spa):
    inst, sim, _ = spa
    inst.smu1.enable_outputs()
    inst.smu2.enable_outputs()
    inst.smu1.voltage(-12.0)  # a held gate bias programs the device while time passes
    inst.smu1.voltage(0.0)
    inst.smu2.source_config(constants.VOutputRange.AUTO, compliance=1e-9)
    inst.smu2.voltage(1.0)
    assert inst.smu2.current() == pytest.approx(1e-9)
    assert inst.smu2.current.measurement_status == constants.MeasurementStatus.C


def test_qcodes_staircase_sweep(spa):
    inst, sim, _ = spa
    inst.smu1.enable_outputs()
    inst.smu2.enable_outputs()
    inst.smu2.source_config(constants.VOutputRange.AUTO, compliance=1e-3)
    inst.smu2.voltage(1.0)
    inst.smu1.setup_staircase_sweep(v_start=-5.0, v_end=5.0, n_steps=11, i_comp=1e-3, delay=5e-3)
    inst.set_measurement_mode(constants.MM.Mode.STAIRCASE_SWEEP, [1, 2])
    inst.run_iv_staircase_sweep.set_names_labels_and_units(("gate", "drain"))
    _gate, drain = inst.run_iv_staircase_sweep()
    setpoints = np.asarray(inst.run_iv_staircase_sweep.setpoints[1][0])
    np.testing.assert_allclose(setpoints, np.linspace(-5, 5, 11))
    drain = np.asarray(drain)
    assert drain.shape == (11,)
    # n-type channel turning on along the gate sweep; off, at the leakage floor, only the
    # read noise (1 %) moves it
    assert np.all(np.diff(drain) > -0.03 * drain[1:])
    assert drain[-1] > 10 * drain[0]
    assert "*LRN? 33" in sim.commands and "XE" in sim.commands
    assert not sim.errors
