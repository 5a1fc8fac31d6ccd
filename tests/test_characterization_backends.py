"""The characterisation procedures run unchanged through other backends and agree with sim://.

The simulated Keysight B1500A serves the FLEX command set on a local TCP socket, its SMUs and
SPGU wired to one simulated device; the board firmware runs as the host port on a pty and
under QEMU, its DAC/ADC traffic answered by the simulated chip. The same devices (same seed)
measured directly through `sim://`, with the same history, must give the same curves within
noise.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from neuroflow_hil.backends.sim import SimChip
from neuroflow_hil.characterization.figures import extract
from neuroflow_hil.characterization.procedures import run_procedure
from neuroflow_hil.characterization.store import RunStore
from neuroflow_hil.cli import cli
from neuroflow_hil.driver.registry import open_chip
from neuroflow_hil.instruments.b1500.server import B1500Server
from neuroflow_hil.instruments.b1500.simulator import SimulatedB1500

SEED = 5
PROCEDURES = [
    ("transfer", {}),
    ("pulse-train", {}),
    ("amplitude", {}),
    ("width", {}),
    ("switching", {}),
    ("endurance", {"cycles": 400, "read_every": 50}),
    ("retention", {"per_decade": 2}),
]
# Read noise is 1 % (0.004 decades) plus a floor; where the two paths draw it separately (the
# analyzer's sweep reads) and on the steep part of a transfer curve, a point may differ more.
MAX_RMS_DECADES = 0.02
MAX_POINT_DECADES = 0.1


def _device() -> SimChip:
    return SimChip("sim://?rows=1&cols=1", rows=1, cols=1, seed=SEED)


@pytest.fixture()
def b1500_url() -> Iterator[str]:
    with B1500Server(SimulatedB1500(_device())) as server:
        yield f"visa://{server.resource}"


@pytest.mark.parametrize(("name", "params"), PROCEDURES, ids=[p[0] for p in PROCEDURES])
def test_procedure_through_simulated_b1500_agrees_with_sim(
    tmp_path: Path, b1500_url: str, name: str, params: dict
) -> None:
    with RunStore(tmp_path / "r.db") as store:
        with open_chip(b1500_url) as chip:
            via = run_procedure(chip, store, name, params, progress=False).run_id
        with _device() as chip:
            direct = run_procedure(chip, store, name, params, progress=False).run_id
        rec = store.get_run(via)
        assert rec.status == "completed" and rec.chip_info["backend"] == "visa"
        assert "B1500" in rec.instrument  # the analyzer's *IDN? identity is recorded
        a, b = store.points(via), store.points(direct)
        assert a.step.tolist() == b.step.tolist() and a.series.tolist() == b.series.tolist()
        np.testing.assert_allclose(a.x, b.x, rtol=1e-6, atol=1e-9)
        diff = np.abs(np.log10(a.y) - np.log10(b.y))
        rms = float(np.sqrt(np.mean(diff**2)))
        assert rms < MAX_RMS_DECADES and diff.max() < MAX_POINT_DECADES, (name, rms, float(diff.max()))
        fa, fb = extract(rec, a), extract(store.get_run(direct), b)
    if name == "transfer":
        assert fa["memory_window_v"] == pytest.approx(fb["memory_window_v"], abs=0.3)
        assert fa["clockwise"] and fb["clockwise"]
    if name == "switching":
        assert fa["delta_ids_a"] == pytest.approx(fb["delta_ids_a"], rel=0.05)


def test_characterize_command_through_simulated_b1500(tmp_path: Path, b1500_url: str) -> None:
    db = tmp_path / "r.db"
    res = CliRunner().invoke(
        cli, ["characterize", "transfer", "--chip", b1500_url, "--db", str(db), "--no-progress", "--json"]
    )
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    assert out["status"] == "completed"
    assert abs(out["figures"]["memory_window_v"] - 11.2) < 1.0
    res = CliRunner().invoke(cli, ["characterize", "switching", "--chip", b1500_url, "--amplitude-v", "-16"])
    assert res.exit_code == 2 and res.output.startswith("error: switching: gate voltage -16 V exceeds")


# ----- the board firmware (host port on a pty, and under QEMU) -----------------------------------
# One board, one history: the sequence runs on the emulated board and on one sim:// chip.
BOARD_SEQUENCE = [
    ("transfer", {}),
    ("pulse-train", {}),
    ("switching", {}),
    ("endurance", {"cycles": 300, "read_every": 50}),
    ("retention", {"per_decade": 2}),
    ("variation", {}),
]
# The firmware path quantises gate voltages (DAC) and currents (ADC with range switching) and
# draws the devices' cycle noise in another order, so it agrees less tightly than the analyzer.
BOARD_RMS_DECADES = 0.08
BOARD_POINT_DECADES = 0.5


@pytest.fixture(scope="module", params=["mcu-pty", "mcu-qemu"])
def board_runs(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory):  # noqa: ANN201
    from backends import PROVIDERS

    db = tmp_path_factory.mktemp(request.param) / "r.db"
    pairs = []
    with RunStore(db) as store, SimChip("sim://?seed=7", seed=7) as direct, PROVIDERS[request.param]() as url:
        # A loaded CI machine can stall the emulator for longer than the link's default
        # per-try timeout; the firmware's retry cache makes the longer wait safe.
        url += ("&" if "?" in url else "?") + "timeout=0.5"
        for name, params in BOARD_SEQUENCE:
            with open_chip(url) as chip:
                via = run_procedure(chip, store, name, params, progress=False).run_id
            pairs.append((name, via, run_procedure(direct, store, name, params, progress=False).run_id))
        yield request.param, store, pairs


def test_procedures_through_the_board_firmware_agree_with_sim(board_runs) -> None:  # noqa: ANN001
    kind, store, pairs = board_runs
    for name, via, direct in pairs:
        rec = store.get_run(via)
        assert rec.status == "completed" and rec.chip_info["backend"] == "mcu", kind
        assert rec.firmware_version  # the firmware's version is recorded with the run
        a, b = store.points(via), store.points(direct)
        assert a.step.tolist() == b.step.tolist() and a.series.tolist() == b.series.tolist()
        diff = np.abs(np.log10(a.y) - np.log10(b.y))
        rms = float(np.sqrt(np.mean(diff**2)))
        assert rms < BOARD_RMS_DECADES and diff.max() < BOARD_POINT_DECADES, (
            kind,
            name,
            rms,
            float(diff.max()),
        )
        fa, fb = extract(rec, a), extract(store.get_run(direct), b)
        if name == "transfer":
            assert fa["memory_window_v"] == pytest.approx(fb["memory_window_v"], abs=0.5), kind
        elif name == "switching":
            assert fa["delta_ids_a"] == pytest.approx(fb["delta_ids_a"], rel=0.1), kind
        elif name == "endurance":
            assert np.log10(fa["on_off_ratio_min"] / fb["on_off_ratio_min"]) == pytest.approx(0, abs=0.2)
        elif name == "variation":
            assert fa["spread_cv_mean"] == pytest.approx(fb["spread_cv_mean"], abs=0.05), kind


@pytest.mark.parametrize(
    ("name", "params"),
    [("width", {}), ("switching", {}), ("pulse-train", {"width_s": 2e-4})],
    ids=["width-10us", "switching-100us", "train-200us"],
)
def test_instrument_limits_refuse_before_any_command(tmp_path: Path, name: str, params: dict) -> None:
    """Without an SPGU the gate pulses come from a pulsed SMU (0.5 ms..2 s): short pulses are
    within the board's limits but not the instrument's, and must be refused before sending."""
    from neuroflow_hil.driver.errors import LimitError

    instrument = SimulatedB1500(_device())
    with B1500Server(instrument) as server, open_chip(f"visa://{server.resource}?spgu=0") as chip:
        sent = len(instrument.commands)
        with RunStore(tmp_path / "r.db") as store:
            with pytest.raises(
                LimitError, match=r"pulse width .* s is outside .*0\.0005\.\.[12] s; nothing was sent"
            ):
                run_procedure(chip, store, name, params, progress=False)
            assert store.list_runs() == []
        assert len(instrument.commands) == sent


@pytest.mark.slow
def test_all_through_simulated_b1500_and_switch_matrix_meets_every_target(tmp_path: Path) -> None:
    """The whole Fig. 2 set through the FLEX path, the B2201A matrix routing the 4x4 array."""
    from backends import PROVIDERS

    with PROVIDERS["visa-b1500-matrix"]() as url:
        res = CliRunner().invoke(
            cli, ["characterize", "all", "--chip", url, "--db", str(tmp_path / "r.db"), "--no-progress"]
        )
    assert res.exit_code == 0, res.output
    assert "all targets met: yes" in res.output and " FAIL " not in res.output
    passed = {
        ln.split()[1] for ln in res.output.splitlines() if ln.strip().startswith("Fig.") and "PASS" in ln
    }
    assert passed == {"2b", "S4", "2c", "2d", "2e", "2f", "2g", "2h", "2l"}
    with RunStore(tmp_path / "r.db") as store:
        assert {r.chip_info["backend"] for r in store.list_runs()} == {"visa"}
