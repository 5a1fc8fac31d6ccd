"""Procedures, `characterize`, `runs`: the Fig. 2 targets on sim://, plots, exports, safety."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import xarray as xr
from click.testing import CliRunner

from neuroflow_hil.backends.sim import SimChip
from neuroflow_hil.characterization.plots import draw
from neuroflow_hil.characterization.procedures import ALL_SEQUENCE, PROCEDURES, collect_points, run_procedure
from neuroflow_hil.characterization.store import RunStore
from neuroflow_hil.cli import cli
from neuroflow_hil.driver.errors import LimitError

TARGETS = {"2b", "S4", "2c", "2d", "2e", "2f", "2g", "2h", "2l"}


@pytest.fixture(scope="module")
def fig2_db(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """`characterize all --chip sim://` once; the tests below read its database."""
    db = tmp_path_factory.mktemp("fig2") / "runs.db"
    res = CliRunner().invoke(
        cli, ["characterize", "all", "--chip", "sim://", "--db", str(db), "--no-progress"]
    )
    return db, res.output + f"\nexit={res.exit_code}"


def _invoke(*args: str) -> tuple[int, str]:
    res = CliRunner().invoke(cli, list(args))
    return res.exit_code, res.output


def test_all_reproduces_every_calibration_target(fig2_db: tuple[Path, str]) -> None:
    db, out = fig2_db
    assert out.endswith("exit=0"), out
    assert "all targets met: yes" in out
    passed = {
        line.split()[1] for line in out.splitlines() if line.strip().startswith("Fig.") and "PASS" in line
    }
    assert passed == TARGETS, out
    assert " FAIL " not in out
    with RunStore(db) as store:
        runs = store.list_runs()
        assert [r.procedure for r in runs] == [name for name, _ in ALL_SEQUENCE]
        assert {r.status for r in runs} == {"completed"} and {r.group_id for r in runs} == {1}
        assert all(r.steps_done > 0 for r in runs)
        assert runs[0].chip_info["backend"] == "sim" and runs[0].calibration
        assert store.integrity_check() == "ok"


def test_show_json_has_metadata_and_memory_window(fig2_db: tuple[Path, str]) -> None:
    db, _ = fig2_db
    code, out = _invoke("runs", "show", "1", "--db", str(db), "--json")
    assert code == 0, out
    d = json.loads(out)
    assert d["procedure"] == "transfer" and d["status"] == "completed" and d["chip_url"] == "sim://"
    assert d["params"]["procedure"]["v_max"] == [5.0, 7.5, 10.0, 12.5, 15.0]
    assert abs(d["figures"]["memory_window_v"] - 11.2) < 1.0 and d["figures"]["clockwise"] is True
    w = d["figures"]["memory_window_by_v_max_v"]
    by_v = sorted((float(k), v) for k, v in w.items())
    assert [k for k, _ in by_v] == [5, 7.5, 10, 12.5, 15] and np.all(np.diff([v for _, v in by_v]) > 0)
    assert [t["figure"] for t in d["targets"]] == ["2b", "S4"]
    assert [e["event"] for e in d["events"]] == ["started", "completed"]
    code, out = _invoke("runs", "show", "5", "--db", str(db))
    assert code == 0 and "delta_ids_a" in out and "Fig. 2e  PASS" in out
    code, out = _invoke("runs", "list", "--db", str(db))
    assert code == 0 and len(out.strip().splitlines()) == 1 + len(ALL_SEQUENCE)


def test_plot_draws_every_panel_with_units(fig2_db: tuple[Path, str], tmp_path: Path) -> None:
    db, _ = fig2_db
    for ext in ("png", "svg"):
        out = tmp_path / f"fig2.{ext}"
        code, text = _invoke("runs", "plot", "g1", "--db", str(db), "-o", str(out))
        assert code == 0, text
        head = out.read_bytes()[:200]
        assert head.startswith(b"\x89PNG") if ext == "png" else b"<svg" in out.read_bytes()[:2000]
    with RunStore(db) as store:
        data = [(r, store.points(r.id)) for r in store.list_runs()]
    fig = draw(data)
    axes = [ax for ax in fig.axes if ax.axison]
    assert len(axes) == len(data)
    for ax in axes:
        assert ax.get_xlabel() and ax.get_ylabel()
        assert ax.lines or ax.collections
    units = " ".join(ax.get_ylabel() for ax in axes)
    assert "(A)" in units and "(µS)" in units and "(µA)" in units
    assert axes[0].get_yscale() == "log" and "V_{gs}" in axes[0].get_xlabel()
    code, text = _invoke("runs", "plot", "1", "--db", str(db), "-o", str(tmp_path / "fig.bmp"))
    assert code == 2 and text.startswith("error:")


def test_export_csv_and_netcdf_load_in_pandas_and_xarray(fig2_db: tuple[Path, str], tmp_path: Path) -> None:
    db, _ = fig2_db
    with RunStore(db) as store:
        pts = {r.id: store.points(r.id) for r in store.list_runs()}
    code, out = _invoke("runs", "export", "1,7", "--db", str(db), "-o", str(tmp_path / "x.csv"))
    assert code == 0, out
    df = pd.read_csv(tmp_path / "x.csv")
    assert len(df) == len(pts[1]) + len(pts[7])
    t = df[df.run_id == 1]
    assert (
        (t.x_name == "vgs_v").all() and np.allclose(t.x, pts[1].x) and np.allclose(t.ids_a, pts[1].y, rtol=0)
    )
    assert set(df[df.run_id == 7].series) == {"high", "low"}

    code, out = _invoke("runs", "export", "g1", "--db", str(db), "-o", str(tmp_path / "x.nc"))
    assert code == 0, out
    with xr.open_dataset(tmp_path / "x.nc") as ds:
        assert ds.sizes["point"] == sum(len(p) for p in pts.values())
        sel = ds.where(ds.run_id == 8, drop=True)
        assert np.allclose(sel.ids.values, pts[8].y, rtol=0)
        assert sel.series.values.tolist() == pts[8].series.tolist()
        assert set(sel.x_name.values.tolist()) == {"time_s"}
        assert ds.ids.attrs["units"] == "A"
        meta = json.loads(ds.attrs["runs_json"])
        assert [m["procedure"] for m in meta] == [name for name, _ in ALL_SEQUENCE]


class CountingSim(SimChip):
    """The simulated chip, counting every command that reaches the backend."""

    def __init__(self) -> None:
        super().__init__("sim://?seed=1")
        self.commands = 0

    def _apply_pulses(self, amps, widths):  # noqa: ANN001, ANN202
        self.commands += 1
        return super()._apply_pulses(amps, widths)

    def _read_currents(self, vds_v, vgs_v):  # noqa: ANN001, ANN202
        self.commands += 1
        return super()._read_currents(vds_v, vgs_v)

    def _pulse_and_read(self, amps, widths, vds_v, vgs_v):  # noqa: ANN001, ANN202
        self.commands += 1
        return super()._pulse_and_read(amps, widths, vds_v, vgs_v)

    def _sweep_transfer(self, cell, vgs, vds_v, dwell_s):  # noqa: ANN001, ANN202
        self.commands += 1
        return super()._sweep_transfer(cell, vgs, vds_v, dwell_s)

    def _wait(self, seconds):  # noqa: ANN001, ANN202
        self.commands += 1
        return super()._wait(seconds)


# One request beyond the sim board's limits (|V_gs| 15 V, widths 1 µs..1 s, V_ds 0..2 V,
# read gate bias 10 V) per procedure; many only show late in the sequence.
BEYOND = [
    ("transfer", {"v_max": "5,10,16"}, "gate voltage 16 V"),
    ("transfer", {"dwell_s": 2.0}, "pulse width 2 s"),
    ("pulse-train", {"amplitude_v": 15.5}, "gate voltage 15.5 V"),
    ("pulse-train", {"reset_v": 20}, "gate voltage 20 V"),
    ("amplitude", {"amplitudes_v": "-3,-6,-9,-12,-16"}, "gate voltage -16 V"),
    ("amplitude", {"reset_v": 15.1}, "gate voltage 15.1 V"),
    ("width", {"widths_s": "1e-4,1e-3,5"}, "pulse width 5 s"),
    ("width", {"widths_s": "1e-7,1e-3"}, "pulse width 1e-07 s"),
    ("switching", {"amplitude_v": -18}, "gate voltage -18 V"),
    ("switching", {"vgs_read_v": 12}, "read gate bias 12 V"),
    ("switching", {"vds_v": 3}, "V_ds 3 V"),
    ("endurance", {"amplitude_v": 20}, "gate voltage 20 V"),
    ("retention", {"width_s": 1e-8}, "pulse width 1e-08 s"),
    ("variation", {"vds_v": -1}, "V_ds -1 V"),
]


@pytest.mark.parametrize(
    ("name", "params", "message"), BEYOND, ids=[f"{n}-{next(iter(p))}" for n, p, _ in BEYOND]
)
def test_beyond_limits_refuses_before_sending_anything(
    tmp_path: Path, name: str, params: dict, message: str
) -> None:
    chip = CountingSim()
    with RunStore(tmp_path / "r.db") as store:
        with pytest.raises(LimitError, match=message):
            run_procedure(chip, store, name, params, progress=False)
        assert chip.commands == 0
        assert store.list_runs() == []  # refused before a run was even recorded
        with pytest.raises(LimitError):
            collect_points(chip, name, params)
        assert chip.commands == 0


def test_beyond_limits_on_the_command_line_is_one_error_line(tmp_path: Path) -> None:
    db = tmp_path / "r.db"
    code, out = _invoke("characterize", "switching", "--amplitude-v", "-20", "--db", str(db))
    assert code == 2
    assert out.strip().splitlines() == [
        "error: switching: gate voltage -20 V exceeds the limit |V_gs| <= 15 V; nothing was sent"
    ]
    with RunStore(db) as store:
        assert store.list_runs() == []


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            ["characterize", "width", "--widths-s", "fast"],
            "parameter widths_s must be a comma-separated list",
        ),
        (["characterize", "transfer", "--cell", "9,9"], "cell 9,9 is outside the 4x4 array"),
        (["characterize", "transfer", "--cell", "x"], "--cell must be ROW,COL"),
        (["characterize", "endurance", "--cell", "1,1"], "endurance measures every cell of the array"),
        (["characterize", "endurance", "--cycles", "0"], "cycles must be at least 1"),
        (["characterize", "retention", "--states", "medium"], "retention states must be high and/or low"),
        (["characterize", "retention", "--t-max-s", "0.5"], "t_max_s (0.5) must not be below t_min_s (1)"),
        (["characterize", "transfer", "--step-v", "0"], "parameter step_v must be positive"),
        (["characterize", "transfer", "--step-v", "1e-6"], "use a larger step_v"),
        (["characterize", "transfer", "--chip", "nope://"], "no chip backend for 'nope://'"),
        (["characterize", "transfer", "--resume", "1"], "no run 1"),
        (["runs", "show", "3"], "no run 3"),
    ],
)
def test_user_mistakes_are_one_error_line(tmp_path: Path, args: list[str], message: str) -> None:
    RunStore(tmp_path / "r.db").close()  # an empty store: "no run 1" rather than "no database"
    code, out = _invoke(*args, "--db", str(tmp_path / "r.db"))
    assert code == 2, out
    assert out.startswith("error:") and message in out and "Traceback" not in out


def test_single_cell_procedures_use_the_chosen_cell(tmp_path: Path) -> None:
    with RunStore(tmp_path / "r.db") as store, SimChip("sim://?seed=9") as chip:
        run = run_procedure(chip, store, "pulse-train", {"n_pulses": 3}, cell=(2, 3), progress=False)
        pts = store.points(run.run_id)
        assert pts.cells() == [(2, 3)] and pts.x.tolist() == [1, 2, 3, 4, 5, 6]
        assert pts.series.tolist() == ["potentiate"] * 3 + ["depress"] * 3
        # The other devices were not programmed by the train.
        assert chip.model.shift()[0, 0] == pytest.approx(0.0, abs=1e-6)


def test_every_procedure_has_a_panel_an_extractor_and_parameters() -> None:
    from neuroflow_hil.characterization import figures, plots

    for name, proc in PROCEDURES.items():
        assert name in plots._PANELS and name in figures._EXTRACTORS
        params = proc.resolve({})
        assert set(params) == {p.name for p in proc.params}


@pytest.mark.parametrize("fraction", [0.01, 0.5, 0.9])
def test_runs_cut_short_still_show_and_plot(
    fig2_db: tuple[Path, str], tmp_path: Path, fraction: float
) -> None:
    """Aborted or interrupted runs hold any prefix of their points; show and plot cope."""
    from neuroflow_hil.characterization.store import Point

    db = tmp_path / "cut.db"
    with RunStore(fig2_db[0]) as src, RunStore(db) as dst:
        for rec in src.list_runs():
            pts = src.points(rec.id)
            run = dst.create_run(rec.procedure, rec.params, rec.chip_url, rec.chip_info, rec.total_steps)
            n = int(len(pts) * fraction)
            dst.add_steps(
                run,
                [
                    [
                        Point(
                            int(pts.step[k]),
                            str(pts.series[k]),
                            int(pts.row[k]),
                            int(pts.col[k]),
                            pts.x[k],
                            pts.y[k],
                        )
                    ]
                    for k in range(n)
                ],
            )
            dst.finish(run, "aborted", "interrupted by the user")
    code, out = _invoke("runs", "show", "1-9", "--db", str(db), "--json")
    assert code == 0, out
    assert [d["status"] for d in json.loads(out)] == ["aborted"] * 9
    code, out = _invoke("runs", "plot", "1-9", "--db", str(db), "-o", str(tmp_path / "cut.png"))
    assert code == 0, out
    code, out = _invoke("runs", "export", "1-9", "--db", str(db), "-o", str(tmp_path / "cut.nc"))
    assert code == 0, out


def test_rehearsal_applies_a_backends_own_pulse_check_to_every_pulse(tmp_path: Path) -> None:
    """A backend may refuse pulses its board limits allow (an instrument's pulse module);
    the rehearsal meets that refusal before the first real command."""

    class PickyInstrument(CountingSim):
        def _check_instrument_pulse(self, amplitude_v: float, width_s: float) -> None:
            if amplitude_v > 7.0 and width_s < 1e-3:
                raise LimitError(f"{amplitude_v:g} V pulses need >= 1 ms, not {width_s:g} s")

    chip = PickyInstrument()
    with RunStore(tmp_path / "r.db") as store:
        # Only the depressing half of the train (+7.5 V), late in the sequence, is refused.
        with pytest.raises(LimitError, match=r"pulse-train: 7.5 V pulses need >= 1 ms.*; nothing was sent"):
            run_procedure(chip, store, "pulse-train", {"width_s": 5e-4, "reset_v": 5}, progress=False)
        assert chip.commands == 0 and store.list_runs() == []
        run_procedure(chip, store, "pulse-train", {"width_s": 1e-3}, progress=False)
        assert chip.commands > 0
