"""Calibration fitting round trip: a simulated chip with known, non-default parameters and its
usual cycle-to-cycle and read noise is measured, `neuroflow-hil calibrate` fits the runs, and
the fit must return those parameters and reproduce the measured curves through `sim://`."""

from __future__ import annotations

import json
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from neuroflow_hil.characterization.fit import make_target, params_for, quality
from neuroflow_hil.characterization.procedures import run_procedure
from neuroflow_hil.characterization.store import RunStore
from neuroflow_hil.cli import cli
from neuroflow_hil.driver.registry import open_chip
from neuroflow_hil.physics.calibration import Variation, load_calibration

# The device: every fitted parameter moved away from the default calibration. It has no
# device-to-device spread (it is one device), but keeps the default noise.
TRUE = {
    "transfer": {"vt_neutral_v": 0.35, "k_a_per_v": 8.0e-6, "ss_v": 0.55},
    "programming": {"coupling_ratio": 0.55, "rate_ref_per_s": 30.0},
    "retention": {"loss_per_decade": 0.02},
}
# Stated tolerances (relative, except the threshold in volts). V_t and the current prefactor
# trade off against each other below threshold, and the tunnelling rate against its field
# exponent, so those pairs are known less tightly than the window and the swing.
TOLERANCE = {
    "transfer.vt_neutral_v": ("abs", 0.2),
    "transfer.k_a_per_v": ("rel", 0.15),
    "transfer.ss_v": ("rel", 0.05),
    "programming.coupling_ratio": ("rel", 0.03),
    "programming.rate_ref_per_s": ("rel", 0.15),
    "retention.loss_per_decade": ("rel", 0.15),
}
MEASURE = [
    ("transfer", {"v_max": "7.5,10", "step_v": 0.2}),
    ("pulse-train", {}),
    ("amplitude", {}),
    ("width", {}),
    # states inside the window (7.5 V pulses), where the current follows the stored charge:
    # at ±15 V the high state sits at the series resistance's limit and the low one at the
    # off-state floor, and neither shows the charge leaking
    ("retention", {"per_decade": 2, "amplitude_v": 7.5}),
]


@pytest.fixture(scope="module")
def measured(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, list[int]]:
    d = tmp_path_factory.mktemp("fit")
    truth = load_calibration().with_params(**TRUE, variation={f.name: 0.0 for f in fields(Variation)})
    truth_file = d / "truth.toml"
    truth.save(truth_file)
    db = d / "runs.db"
    ids = []
    with RunStore(db) as store:
        for name, params in MEASURE:
            with open_chip(f"sim://?seed=3&calibration={truth_file}") as chip:
                ids.append(run_procedure(chip, store, name, params, progress=False).run_id)
    return d, db, ids


def test_fit_recovers_known_parameters_within_stated_tolerances(
    measured: tuple[Path, Path, list[int]],
) -> None:
    d, db, ids = measured
    out = d / "fitted.toml"
    res = CliRunner().invoke(
        cli, ["calibrate", "--db", str(db), "--runs", f"{ids[0]}-{ids[-1]}", "-o", str(out), "--json"]
    )
    assert res.exit_code == 0, res.output
    report = json.loads(res.output)
    assert report["success"]
    assert set(report["params"]) == set(TOLERANCE)
    fitted = load_calibration(out)
    assert fitted.name == "fitted" and "runs" in fitted.description
    default = load_calibration()
    for key, (kind, tol) in TOLERANCE.items():
        section, name = key.split(".")
        want = TRUE[section][name]
        got = getattr(getattr(fitted, section), name)
        start = getattr(getattr(default, section), name)
        err = abs(got - want) if kind == "abs" else abs(got / want - 1)
        assert err <= tol, f"{key}: fitted {got:g}, true {want:g} (start {start:g})"
        start_err = abs(start - want) if kind == "abs" else abs(start / want - 1)
        assert err < start_err, f"{key} did not move towards the truth"
    # Fit quality per target is reported and good (decades of log10 I_ds).
    q = {row["label"]: row for row in report["quality"]}
    assert len(q) == len(MEASURE)
    for row in q.values():
        assert row["rms_decades"] < 0.1 and row["r2_log"] > 0.99, row
        # ... and each run's headline figure (memory window, ΔG, on/off ratio) is reproduced.
        assert row["figure"] and row["measured"] is not None, row
        if row["figure"] == "memory_window_v":
            assert abs(row["model"] - row["measured"]) < 0.3, row
        elif row["figure"] == "delta_g_max_s":
            # one pulse's ΔG on the way to the on state, where V_t and the current prefactor
            # trade off (see TOLERANCE): within 20 %
            assert row["model"] == pytest.approx(row["measured"], rel=0.2), row
        else:
            assert row["model"] == pytest.approx(row["measured"], rel=0.1), row


def test_fitted_calibration_reproduces_the_measured_curves(measured: tuple[Path, Path, list[int]]) -> None:
    """Measure again through `sim://?calibration=FILE` with new noise (another seed): the fitted
    calibration must match the measured curves as well as the true one does, within noise.

    The measured device has no spread, so each calibration is compared as one device too
    (spread set to zero); the fit itself keeps the starting calibration's spread.
    """
    d, db, ids = measured
    if not (d / "fitted.toml").exists():
        pytest.fail("the fit test did not write the calibration")
    no_spread = {f.name: 0.0 for f in fields(Variation)}
    files = {}
    for label, src in (("fitted", d / "fitted.toml"), ("truth", d / "truth.toml"), ("default", None)):
        files[label] = d / f"{label}-device.toml"
        load_calibration(src).with_params(variation=no_spread).save(files[label])
    with RunStore(db) as store:
        for run_id, (name, params) in zip(ids, MEASURE, strict=True):
            meas = store.points(run_id)
            rms = {}
            for label, path in files.items():
                with open_chip(f"sim://?seed=8&calibration={path}") as chip:
                    again = store.points(run_procedure(chip, store, name, params, progress=False).run_id)
                assert again.step.tolist() == meas.step.tolist()
                diff = np.log10(again.y) - np.log10(meas.y)
                rms[label] = float(np.sqrt(np.mean(diff**2)))
            assert rms["fitted"] < 0.1, (name, rms)
            assert rms["fitted"] <= 1.25 * rms["truth"] + 0.01, (name, rms)
            assert rms["fitted"] < 0.5 * rms["default"], (name, rms)


def test_fit_quality_of_the_truth_itself_is_near_noise(measured: tuple[Path, Path, list[int]]) -> None:
    d, db, ids = measured
    truth = load_calibration(d / "truth.toml")
    with RunStore(db) as store:
        targets = [make_target(store.get_run(i), store.points(i)) for i in ids]
    assert [p.key for p in params_for([t.run.procedure for t in targets])] == list(TOLERANCE)
    for q in quality(truth, targets):
        assert q.rms_decades < 0.1


def test_calibrate_rejects_bad_requests(measured: tuple[Path, Path, list[int]], tmp_path: Path) -> None:
    _, db, _ = measured
    runner = CliRunner()
    for args, message in (
        (["--runs", "1", "-o", str(tmp_path / "c.txt")], "must end in .toml"),
        (
            ["--runs", "1", "-o", str(tmp_path / "c.toml"), "--params", "transfer.alpha"],
            "cannot fit transfer.alpha",
        ),
        (["--runs", "99", "-o", str(tmp_path / "c.toml")], "no run 99"),
        (["--runs", "1", "-o", str(tmp_path / "nope" / "c.toml")], "folder does not exist"),
    ):
        res = runner.invoke(cli, ["calibrate", "--db", str(db), *args])
        assert res.exit_code == 2 and res.output.startswith("error:") and message in res.output, res.output
