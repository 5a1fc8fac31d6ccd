"""The simulated B2201A switch matrix over TCP: SCPI behaviour, QCoDeS's own B2201 driver
against it, and `visa://...?matrix=` reaching every device of a simulated 4x4 array."""

from __future__ import annotations

import itertools
from collections.abc import Iterator

import numpy as np
import pytest
import pyvisa

# qcodes is in the dev extra: a missing install fails here instead of skipping.
from qcodes.instrument_drivers.Keysight.keysight_b220x import KeysightB2201

from neuroflow_hil import open_chip
from neuroflow_hil.backends.sim import SimChip
from neuroflow_hil.characterization import protocols
from neuroflow_hil.driver.errors import ConfigError
from neuroflow_hil.instruments.b1500.server import B1500Server
from neuroflow_hil.instruments.b1500.simulator import SimulatedB1500
from neuroflow_hil.instruments.b2200.driver import channel_list
from neuroflow_hil.instruments.b2200.simulator import SimulatedB2201
from neuroflow_hil.instruments.b2200.wiring import ArrayWiring

SEED = 9
_names = itertools.count()


@pytest.fixture()
def bench() -> Iterator[tuple[SimulatedB1500, SimulatedB2201, str, str]]:
    analyzer = SimulatedB1500(SimChip("sim://", seed=SEED))
    matrix = SimulatedB2201(analyzer)
    with B1500Server(analyzer) as a, B1500Server(matrix) as m:
        yield analyzer, matrix, a.resource, m.resource


def _url(a: str, m: str) -> str:
    return f"visa://{a}?matrix={m}&rows=4&cols=4"


def test_wiring_and_channel_lists():
    w = ArrayWiring(4, 4)
    assert w.pins((0, 0)) == (1, 2, 3) and w.pins((3, 3)) == (46, 47, 48)
    assert channel_list(w.measure_paths((1, 2))) == "(@00119,00220,00321)"
    assert channel_list(w.gate_paths([(0, 0), (0, 1)])) == "(@00101,00303,00104,00306)"
    with pytest.raises(ConfigError, match="48"):
        ArrayWiring(5, 4)


def test_scpi_errors_go_to_the_queue(bench):
    _, _, _, m = bench
    res = pyvisa.ResourceManager("@py").open_resource(
        m, read_termination="\n", write_termination="\n", timeout=5000)
    try:
        res.write(":ROUT:CLOS (@01599)")  # input 15 does not exist
        assert res.query(":SYST:ERR?").startswith("-222,")
        res.write(":ROUTE:BOGUS")
        assert res.query(":SYST:ERR?").startswith("-113,")
        assert res.query(":SYST:ERR?") == '+0,"No error"'
        res.write(":ROUTE:CLOSE (@00101,00202)")  # long mnemonics
        assert res.query(":ROUT:CLOS? (@00101,00203)") == "1,0"
    finally:
        res.close()


def test_qcodes_b2201_driver_routes_the_simulated_matrix(bench):
    analyzer, matrix, _, m = bench
    inst = KeysightB2201(f"matrix{next(_names)}", m, visalib="@py")
    try:
        assert inst.get_idn()["model"] == "B2201A"
        inst.connect_paths([(1, 1), (2, 2), (3, 3)])
        assert inst.connections() == {(1, 1), (2, 2), (3, 3)}
        assert analyzer.gate_mask[0, 0] and analyzer.drain_mask[0, 0]
        assert analyzer.gate_mask.sum() == 1
        with pytest.warns(UserWarning, match="existing connections are not released"):
            inst.connection_rule("single")
        inst.connect(1, 4)  # single route: input 1 leaves device (0,0) for (0,1)'s gate
        assert inst.connections() == {(1, 4), (2, 2), (3, 3)}
        inst.disconnect_all()
        assert inst.connections() == set() and not analyzer.drain_mask.any()
        assert inst.get_error() == '+0,"No error"'
    finally:
        inst.close()


def test_every_device_through_the_matrix_matches_sim(bench):
    analyzer, matrix, a, m = bench
    direct = SimChip("sim://", seed=SEED)
    with open_chip(_url(a, m)) as chip:
        assert chip.shape == (4, 4) and "B2201A" in chip.info.extra["matrix"]
        np.testing.assert_allclose(chip.read_currents(), direct.read_currents(), rtol=0.2)
        amps = np.zeros((4, 4))
        amps[1, :] = -10.0  # one row potentiated, the others untouched
        for c in (chip, direct):
            for _ in range(3):
                c.apply_pulses(amps, 1e-3)
        via, ref = chip.read_currents(), direct.read_currents()
        np.testing.assert_allclose(via, ref, rtol=0.3)
        assert np.all(via[1] > 5 * np.delete(via, 1, axis=0).max())
    # one shared pulse shape: one routing of four gates in parallel per pulse
    assert sum(c == ":ROUT:CLOS (@00113,00315,00116,00318,00119,00321,00122,00324)"
               for c in matrix.commands) == 1
    assert matrix.hot_switches == 0


def test_variation_through_the_matrix_agrees_with_sim(bench):
    """Fig. 2l on the bench: the same train on all 16 devices, mean and spread as sim://."""
    _, matrix, a, m = bench

    def spread(chip) -> tuple[float, float]:
        protocols.prepare(chip, 10.0)
        g = protocols.pulse_train(chip, n_pulses=16).current_a.reshape(32, -1)
        return float(g[15].mean()), float((g.std(axis=1) / g.mean(axis=1)).mean())

    mean_sim, cv_sim = spread(SimChip("sim://", seed=SEED))
    with open_chip(_url(a, m)) as chip:
        mean_visa, cv_visa = spread(chip)
    assert mean_visa == pytest.approx(mean_sim, rel=0.2)
    assert 0.02 < cv_visa < 0.4 and cv_visa == pytest.approx(cv_sim, abs=0.05)
    assert matrix.hot_switches == 0


def test_rows_cols_need_a_matrix(bench):
    _, _, a, _ = bench
    with pytest.raises(ConfigError, match="matrix"):
        open_chip(f"visa://{a}?rows=4&cols=4")
