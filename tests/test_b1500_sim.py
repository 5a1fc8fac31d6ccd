"""The simulated B1500A over a real TCP socket (pyvisa-py), the driver and `visa://` on it."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
import pyvisa
from hypothesis import given, settings
from hypothesis import strategies as st

from neuroflow_hil import LimitError, open_chip
from neuroflow_hil.backends.sim import SimChip
from neuroflow_hil.characterization import protocols
from neuroflow_hil.instruments.b1500.driver import B1500, InstrumentError
from neuroflow_hil.instruments.b1500.server import B1500Server
from neuroflow_hil.instruments.b1500.simulator import SimulatedB1500


def _sim(seed: int = 3, **kw) -> SimulatedB1500:
    return SimulatedB1500(SimChip("sim://?rows=1&cols=1", rows=1, cols=1, seed=seed), **kw)


@pytest.fixture()
def served() -> Iterator[tuple[SimulatedB1500, str]]:
    sim = _sim()
    with B1500Server(sim) as srv:
        yield sim, srv.resource


@pytest.fixture()
def raw(served):
    sim, resource = served
    rm = pyvisa.ResourceManager("@py")
    res = rm.open_resource(resource, read_termination="\r\n", write_termination="\r\n",
                           timeout=5000)
    yield sim, res
    res.close()


def test_identity_modules_and_empty_error_queue(raw):
    _, res = raw
    assert res.query("*IDN?").split(",")[:2] == ["Agilent Technologies", "B1500A"]
    assert res.query("UNT? 0") == (
        "B1517A,0;B1517A,0;B1511B,0;B1511B,0;B1525A,0;0,0;0,0;0,0;0,0;0,0"
    )
    assert res.query("ERRX?") == '+0,"No Error."'


@pytest.mark.parametrize(
    "command, code",
    [("FOO 1", 100), ("DV 1,0,abc", 102), ("DV 1", 103), ("CN 1;DV 1,0,150", 120),
     ("DV 7,0,1", 121), ("DV 3,0,1", 150), ("CN 2;DV 2,0,1,0.5", 120)],
)
def test_errors_are_queued_for_errx(raw, command, code):
    _, res = raw
    res.write(command)
    assert res.query("ERRX?").startswith(f"+{code},")
    assert res.query("ERRX?") == '+0,"No Error."'


def test_driver_raises_on_instrument_error(served):
    _, resource = served
    b = B1500.open(resource)
    with pytest.raises(InstrumentError, match="B1500 error 100 after 'FOO 1'"):
        b.write("FOO 1")
    b.close()


def test_compliance_reported_in_the_data_like_the_instrument(raw):
    sim, res = raw
    res.write("CN 1,2")
    res.write("PA 0.01")
    for _ in range(6):  # program the device into its high-current state
        res.write("DV 1,0,-12,0.001")
        res.write("PA 0.005")
    res.write("DV 1,0,0,0.001")
    res.write("DV 2,0,1,1E-06")  # drain compliance 1 uA, far below the device current
    res.write("FMT 1,0")
    item = res.query("TI 2")
    assert item == "CBI+001.000E-06", item
    res.write("FMT 21,0")
    assert res.query("TI 2") == "008BI+1.000000E-06"
    res.write("MM 1,1,2")
    gate, drain = res.query("XE").split(",")
    assert gate.startswith("004AI") and drain.startswith("008BI")  # T for the other channel
    res.write("DV 2,0,1,0.001")
    free = float(res.query("TI 2")[5:])
    assert free > 1e-6 and res.query("ERRX?") == '+0,"No Error."'


def test_visa_chip_clamps_at_compliance_and_says_so(served):
    sim, resource = served
    with open_chip(f"visa://{resource}?compliance=1e-7&spgu=0") as chip:
        for _ in range(4):
            chip.apply_pulses([[-12.0]], 1e-3)
        assert chip.read_currents()[0, 0] == pytest.approx(1e-7)
        assert chip.info.extra["compliance_a"] == 1e-7


def test_requests_beyond_limits_refused_before_sending(served):
    sim, resource = served
    with open_chip(f"visa://{resource}?spgu=0") as chip:
        sent = len(sim.commands)
        with pytest.raises(LimitError, match="board limit"):
            chip.apply_pulses([[-20.0]], 1e-3)  # board: |V_gs| <= 15 V
        with pytest.raises(LimitError, match="0.0005"):
            chip.apply_pulses([[-10.0]], 1e-4)  # SMU pulses need >= 0.5 ms, no SPGU wired
        with pytest.raises(LimitError):
            chip.read_currents(vds_v=5.0)
        with pytest.raises(LimitError):
            chip.sweep_transfer((0, 0), [0.0, 16.0])
        b = chip.b1500  # the driver itself checks the instrument and board limits too
        with pytest.raises(LimitError, match="beyond the B1511B SMU range"):
            b.force_voltage(3, 150.0)
        with pytest.raises(LimitError, match="board limit"):
            b.force_voltage(1, -20.0)
        with pytest.raises(LimitError, match="board limit"):
            b.force_voltage(2, 1.0, compliance_a=0.05)
        with pytest.raises(LimitError, match="no module in slot 9"):
            b.spot_current(9)
        with pytest.raises(LimitError):
            b.smu_pulse(1, -5.0, 3.0)
        assert len(sim.commands) == sent
    with pytest.raises(LimitError, match="compliance"):
        open_chip(f"visa://{resource}?compliance=0.5")


def test_bad_url_options_are_config_errors(served):
    _, resource = served
    from neuroflow_hil.driver.errors import ChipConnectionError, ConfigError

    with pytest.raises(ConfigError, match="unknown option"):
        open_chip(f"visa://{resource}?gates=1")
    with pytest.raises(ConfigError, match="not an SMU"):
        open_chip(f"visa://{resource}?drain=7")
    with pytest.raises(ChipConnectionError):
        open_chip("visa://TCPIP0::127.0.0.1::1::SOCKET?timeout=1")


def test_spgu_pulse_switches_the_device(served):
    """Fig. 2e through the instrument: one -15 V, 100 us SPGU pulse, low -> high state."""
    sim, resource = served
    with open_chip(f"visa://{resource}") as chip:
        assert chip.info.extra["wiring"]["spgu"] == 501
        for _ in range(4):
            chip.apply_pulses([[12.0]], 1e-3)
        low = chip.read_currents()[0, 0]
        chip.apply_pulses([[-15.0]], 1e-4)
        high = chip.read_currents()[0, 0]
        assert high > 100 * low, (low, high)
        assert "SPT 501,1,0,0.0001,2E-08,2E-08" in sim.commands
        assert "SPV 501,1,0,-15" in sim.commands and "SRP" in sim.commands


def test_wait_passes_device_time_through_pa(served):
    sim, resource = served
    with open_chip(f"visa://{resource}") as chip:
        t0 = sim.model.clock_s
        chip.wait(2000.0)
        assert sim.model.clock_s - t0 >= 2000.0
        assert sim.commands.count("PA 655.35") == 3 and "PA 33.95" in sim.commands


def _window(chip) -> float:
    res = protocols.transfer(chip, (0, 0), v_max=10.0, step_v=0.1, dwell_s=5e-3)
    return protocols.memory_window(res)


def _train(chip) -> np.ndarray:
    protocols.prepare(chip, 10.0)
    return protocols.pulse_train(chip, n_pulses=16, amplitude_v=7.5, width_s=1e-3).current_a[:, 0, 0]


def test_procedures_through_instrument_agree_with_sim():
    """The same procedures on sim:// and through the simulated B1500A (same device, seed)."""
    direct = SimChip("sim://?rows=1&cols=1", rows=1, cols=1, seed=5)
    w_sim, train_sim = _window(direct), _train(direct)
    sim = _sim(seed=5)
    with B1500Server(sim) as srv, open_chip(f"visa://{srv.resource}") as chip:
        w_visa, train_visa = _window(chip), _train(chip)
    assert w_sim > 5.0
    assert w_visa == pytest.approx(w_sim, abs=0.5)
    ratio = train_visa / train_sim
    assert np.all((ratio > 0.5) & (ratio < 2.0)), ratio
    # negative pulses first raise the current, positive pulses then lower it
    assert train_visa[15] > 3 * train_visa[0] and train_visa[-1] < train_visa[15] / 3


@pytest.mark.parametrize(
    "raw",
    ["DV 1,0,-20,0.001", "DV 2,0,5", "DV 2,0,1,0.5", "PV 1,0,0,-16,0.001",
     "WV 1,3,0,-16,16,11", "SPV 501,1,0,-20", "SPT 501,1,0,2,2E-08,2E-08", "DI 1,0,1E-06",
     "PT 0,2,3", "CN 1;DV 1,0,-30"],
)
def test_raw_commands_beyond_board_limits_refused(served, raw):
    """Even a hand-written FLEX string to a wired terminal is checked before it is sent."""
    sim, resource = served
    with open_chip(f"visa://{resource}") as chip:
        sent = len(sim.commands)
        with pytest.raises(LimitError):
            chip.b1500.write(raw)
        assert len(sim.commands) == sent
        chip.b1500.write("CN 3;DV 3,0,-30")  # a spare SMU is not a device terminal


@settings(max_examples=60, deadline=None)
@given(
    amp=st.floats(-40, 40, allow_nan=False),
    width=st.floats(1e-8, 3.0),
    spgu=st.booleans(),
)
def test_no_pulse_request_reaches_the_device_beyond_limits(amp, width, spgu):
    """Whatever is asked, the instrument only ever sees gate pulses within the board limits
    and the pulse source's own range; refused requests send nothing."""
    sim = _sim()
    with B1500Server(sim) as srv, open_chip(
        f"visa://{srv.resource}" + ("" if spgu else "?spgu=0")
    ) as chip:
        sent = len(sim.commands)
        lim = chip.limits
        min_width = lim.pulse_width_min_s if spgu else 5e-4
        in_range = abs(amp) <= lim.vgs_max_abs_v and min_width <= width <= lim.pulse_width_max_s
        ok = amp == 0.0 or in_range  # 0 V is no pulse, whatever the width
        if ok:
            chip.apply_pulses([[amp]], width)
        else:
            with pytest.raises(LimitError):
                chip.apply_pulses([[amp]], width)
            assert len(sim.commands) == sent
        for c in sim.commands:
            if c.startswith(("SPV", "PV")):
                assert abs(float(c.split(",")[-1 if c.startswith("SPV") else 3])) <= 15.0


def test_stale_errors_are_drained_at_open_and_adc_setup(served):
    sim, resource = served
    sim.handle("FOO;BAR")  # a previous session left two errors behind
    b = B1500.open(resource)
    try:
        assert not sim.errors
        b.setup(21)
        b.set_adc(2, 1, 2, 1)  # high-resolution ADC, 1 PLC
        b.set_current_range(2, -11)
        assert sim.commands[-6:] == ["AAD 2,1", "ERRX?", "AIT 1,2,1", "ERRX?", "RI 2,-11", "ERRX?"]
        assert sim.smus[2].adc == 1 and sim.smus[2].i_range == -11
    finally:
        b.close()


def test_simulator_knows_the_commands_the_driver_and_qcodes_send():
    understood = set(_sim().understood)
    needed = {"*RST", "*IDN?", "UNT?", "ERRX?", "*LRN?", "CN", "CL", "DZ", "DV", "DI", "TI",
              "TV", "MM", "CMM", "XE", "FMT", "AAD", "AIT", "AV", "RI", "RV", "SSR", "WV",
              "WT", "WM", "PT", "PV", "PA", "SIM", "SPM", "SPT", "SPV", "SPPER", "SPRM",
              "SPUPD", "SRP", "SPP", "SPST?", "TSR", "FL"}
    assert needed <= understood


def test_sweep_abort_at_compliance_like_the_instrument(served):
    """WM 2: the sweep stops at the first compliance; the rest come back as dummy data."""
    sim, resource = served
    b = B1500.open(resource)
    try:
        b.setup(21)
        b.connect([1, 2])
        b.force_voltage(2, 1.0, compliance_a=1e-7)
        got = b.staircase_sweep(1, -5.0, 5.0, 21, [2], compliance_a=1e-3, delay_s=1e-3,
                                abort_at_compliance=True)
        first = next(n for n, r in enumerate(got) if r.compliance)
        assert 0 < first < 20 and got[first].value == pytest.approx(1e-7)
        assert all(r.status & 1 and r.value > 1e100 for r in got[first + 1:])
        assert all(not r.status for r in got[:first])
    finally:
        b.close()


def test_switching_retention_endurance_through_instrument_agree_with_sim():
    """Fig. 2e, 2h and 2g on sim:// and through the simulated B1500A (same device)."""

    def measure(chip) -> tuple[float, float, float, float]:
        sw = protocols.switching(chip).delta_a
        ret = protocols.retention(chip, "high", times_s=[1.0, 1e2, 1e4]).current_a[:, 0, 0]
        end = protocols.endurance(chip, cycles=400, read_every=100)
        return sw, float(ret[-1] / ret[0]), float(end.high_a[-1].item()), float(end.low_a[-1].item())

    ref = measure(SimChip("sim://?rows=1&cols=1", rows=1, cols=1, seed=5))
    with B1500Server(_sim(seed=5)) as srv, open_chip(f"visa://{srv.resource}") as chip:
        via = measure(chip)
    assert via[0] == pytest.approx(ref[0], rel=0.15)  # switching step, ~60 uA
    assert via[1] == pytest.approx(ref[1], rel=0.1)  # retained fraction after 1e4 s
    assert via[2] == pytest.approx(ref[2], rel=0.3) and via[3] == pytest.approx(ref[3], rel=0.5)
    assert via[2] > 1e3 * via[3]  # both endurance states kept far apart


def test_instrument_limits_narrow_the_chip_limits_and_procedures_refuse_up_front(served, tmp_path):
    """Without an SPGU the gate SMU's 0.5 ms pulse minimum is part of `chip.limits`, so the
    switching procedure (100 us pulse) refuses before its first command."""
    from click.testing import CliRunner

    from neuroflow_hil.cli import cli

    sim, resource = served
    with open_chip(f"visa://{resource}?spgu=0") as chip:
        assert chip.limits.pulse_width_min_s == 5e-4
        assert chip.info.limits.pulse_width_min_s == 5e-4
    with open_chip(f"visa://{resource}") as chip:  # the SPGU reaches the board's minimum
        assert chip.limits.pulse_width_min_s == 1e-6
    sent = len(sim.commands)
    result = CliRunner().invoke(cli, [
        "characterize", "switching", "--chip", f"visa://{resource}?spgu=0",
        "--db", str(tmp_path / "runs.db"), "--no-progress",
    ])
    assert result.exit_code == 2, result.output
    assert "nothing was sent" in result.output
    pulses = [c for c in sim.commands[sent:] if c.split(" ")[0] in ("PT", "PV", "SPV", "SRP", "XE")]
    assert pulses == []


def test_module_ranges_hpsmu_200v_and_compliance():
    """A high-power SMU forces up to 200 V and 1 A compliance; the others 100 V / 100 mA."""
    sim = _sim(modules=("B1517A", "B1517A", "B1510A"), spgu=None)
    with B1500Server(sim) as srv:
        b = B1500.open(srv.resource)  # no board guard on spare SMUs
        try:
            b.connect([2, 3])
            b.force_voltage(3, 150.0, compliance_a=0.5)
            assert sim.smus[3].value == 150.0 and not sim.errors
            sent = len(sim.commands)
            with pytest.raises(LimitError, match="B1510A SMU range of \\+-200 V"):
                b.force_voltage(3, 250.0)
            with pytest.raises(LimitError, match="B1517A SMU range of \\+-100 V"):
                b.force_voltage(2, 150.0)
            with pytest.raises(LimitError, match="compliance 0.5 A is outside the B1517A"):
                b.force_voltage(2, 1.0, compliance_a=0.5)
            assert len(sim.commands) == sent
        finally:
            b.close()
