"""Registry, board and calibration files, the simulated chip's options, and the CLI's errors."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from neuroflow_hil import BackendNotFoundError, ConfigError, LimitError, open_chip
from neuroflow_hil.driver.boards import load_board, parse_board
from neuroflow_hil.physics.calibration import DEFAULT_CALIBRATION, load_calibration

CLI = [sys.executable, "-m", "neuroflow_hil.cli"]


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=120)


# ----- registry ---------------------------------------------------------------------------
def test_unknown_scheme_names_known_ones():
    with pytest.raises(BackendNotFoundError, match="sim://"):
        open_chip("nosuch://x")


@pytest.mark.parametrize("url", ["", "sim", "/dev/ttyACM0", 42])
def test_not_a_url(url):
    with pytest.raises(ConfigError):
        open_chip(url)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "url, match",
    [
        ("sim://?seed=abc", "seed"),
        ("sim://?colour=red", "colour"),
        ("sim://?rows=0", "size"),
        ("sim://?calibration=/no/such/file.toml", "not found"),
        ("sim://?board=nosuchboard", "unknown board"),
    ],
)
def test_bad_sim_options(url, match):
    with pytest.raises(ConfigError, match=match):
        open_chip(url)


def test_sim_sizes_and_seed():
    with open_chip("sim://?rows=256&cols=128&seed=3") as big:
        assert big.shape == (256, 128)
        amps = np.zeros(big.shape)
        amps[::2] = -10.0
        before = big.read_currents()
        after = big.pulse_and_read(amps, 1e-3)
        assert np.all(after[::2] > 3 * before[::2])
        np.testing.assert_allclose(after[1::2], before[1::2], rtol=0.1)
    with open_chip("sim://?seed=3") as a, open_chip("sim://?seed=3") as b:
        np.testing.assert_array_equal(a.read_currents(), b.read_currents())


def test_limit_error_leaves_state_untouched():
    with open_chip("sim://?seed=2") as chip:
        ref = chip.read_currents()
        clock = chip.info.extra["clock_s"]
        amps = np.zeros(chip.shape)
        amps[0, 0] = -15.01
        with pytest.raises(LimitError, match="15"):
            chip.apply_pulses(amps, 1e-3)
        assert chip.info.extra["clock_s"] == clock
        np.testing.assert_allclose(chip.read_currents(), ref, rtol=0.1)


def test_per_cell_widths_and_zero_width_for_idle_cells():
    with open_chip("sim://?seed=2") as chip:
        amps = np.zeros(chip.shape)
        amps[0, 0] = -10.0
        widths = np.zeros(chip.shape)
        widths[0, 0] = 1e-3  # idle cells may carry width 0
        before = chip.read_currents()
        after = chip.pulse_and_read(amps, widths)
        assert after[0, 0] > 3 * before[0, 0]
        widths[0, 0] = 0.0
        with pytest.raises(LimitError, match="pulse width"):
            chip.apply_pulses(amps, widths)


def test_wait_advances_the_simulated_clock_only():
    with open_chip("sim://") as chip:
        chip.wait(1e4)
        assert chip.info.extra["clock_s"] >= 1e4
        with pytest.raises(LimitError):
            chip.wait(-1.0)


# ----- board files ------------------------------------------------------------------------
def _sim_board_dict() -> dict:
    return json.loads(json.dumps(load_board("sim").raw))


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda d: d.pop("limits"), r"\[limits\]"),
        (lambda d: d["limits"].pop("vgs_max_abs_v"), "vgs_max_abs_v"),
        (lambda d: d["limits"].__setitem__("vgs_max_abs_v", "high"), "vgs_max_abs_v"),
        (lambda d: d["limits"].__setitem__("vgs_max_abs_v", 400.0), "vgs_max_abs_v"),
        (lambda d: d["board"].__setitem__("rows", 0), "board.rows"),
        (lambda d: d["limits"].__setitem__("pulse_width_min_s", 2.0), "pulse_width_min_s"),
    ],
)
def test_bad_board_names_the_field(edit, match):
    d = _sim_board_dict()
    edit(d)
    with pytest.raises(ConfigError, match=match):
        parse_board(d)


def test_every_shipped_board_parses():
    names = sorted(p.stem for p in (Path(__file__).parent.parent / "boards").glob("*.toml"))
    assert "sim" in names
    for name in names:
        board = load_board(name)
        assert board.limits.vgs_max_abs_v > 0


def test_board_file_not_toml(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[board\nname=")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_board(bad)


# ----- calibration files ------------------------------------------------------------------
def test_calibration_round_trip_and_override(tmp_path):
    cal = load_calibration()
    changed = cal.with_params(transfer={"ss_v": 1.5})
    path = tmp_path / "c.toml"
    changed.save(path)
    again = load_calibration(path)
    assert again.transfer.ss_v == 1.5
    assert again.programming == cal.programming
    with open_chip(f"sim://?calibration={path}") as chip:
        assert chip.info.calibration == again.name


@pytest.mark.parametrize(
    "mutate, match",
    [
        (lambda t: t.replace("ss_v = ", "ss_vv = "), "ss_v"),
        (lambda t: re.sub(r"(?m)^alpha = .*$", 'alpha = "two"', t), "transfer.alpha"),
        (lambda t: t.replace("[noise]", "[noize]"), r"\[noise\]"),
        (lambda t: re.sub(r"(?m)^ss_v = .*$", "ss_v = -1.0", t), "positive"),
        (lambda t: t + "\n[[[", "TOML"),
    ],
)
def test_bad_calibration_names_the_field(tmp_path, mutate, match):
    text = DEFAULT_CALIBRATION.read_text()
    path = tmp_path / "bad.toml"
    path.write_text(mutate(text))
    with pytest.raises(ConfigError, match=match):
        load_calibration(path)


# ----- CLI (a real subprocess) ------------------------------------------------------------
def test_cli_info_json():
    proc = run_cli("info", "--chip", "sim://?seed=1", "--json")
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    assert data["rows"] == 4 and data["cols"] == 4
    assert data["calibration"] == "default"
    assert data["limits"]["vgs_max_abs_v"] == 15.0
    assert data["backend"] == "sim"


def test_cli_help_lists_commands():
    proc = run_cli("--help")
    assert proc.returncode == 0
    for name in ("info", "demo"):
        assert name in proc.stdout


@pytest.mark.parametrize(
    "args, words",
    [
        (("info", "--chip", "bogus://x"), "no chip backend"),
        (("info", "--chip", "sim://?calibration=/nonexistent.toml"), "not found"),
        (("info", "--chip", "sim://?seed=x"), "seed"),
        (("info", "--no-such-option",), "No such option"),
    ],
)
def test_cli_user_errors_are_one_clear_line(args, words):
    proc = run_cli(*args)
    assert proc.returncode == 2
    assert words in proc.stderr
    assert "Traceback" not in proc.stderr
