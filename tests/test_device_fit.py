"""Per-device fits of an array run recover each simulated device's own parameters."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from neuroflow_hil.backends.sim import SimChip
from neuroflow_hil.characterization.device_fit import fit_devices
from neuroflow_hil.characterization.procedures import run_procedure
from neuroflow_hil.characterization.store import RunStore
from neuroflow_hil.driver.errors import ConfigError
from neuroflow_hil.physics.calibration import load_calibration


def test_each_device_is_recovered_from_a_variation_run(tmp_path: Path) -> None:
    # A chip with a wide, known spread in the three fitted parameters (and none in k, which the
    # per-device fit keeps at the calibration's value).
    spread = {"vt_sigma_v": 0.6, "rate_sigma_log": 0.5, "coupling_sigma_rel": 0.1, "k_sigma_log": 0.0}
    cal = load_calibration().with_params(variation=spread)
    with RunStore(tmp_path / "r.db") as store, SimChip(calibration=cal, seed=3) as chip:
        run = run_procedure(chip, store, "variation", {}, progress=False)
        rec, pts = store.get_run(run.run_id), store.points(run.run_id)
        truth = {
            "transfer.vt_neutral_v": np.asarray(chip.model.vt0, float),
            "programming.coupling_ratio": np.asarray(chip.model.coupling, float),
            "programming.rate_ref_per_s": np.log(np.asarray(chip.model.rate_ref, float)),
        }
    seen = []
    dm = fit_devices(rec, pts, load_calibration(), progress=lambda n, total: seen.append((n, total)))
    assert dm.shape == (4, 4) and seen[-1] == (16, 16)
    # The coupling ratio and the rate both scale the injection; one pulse train tells them
    # apart only through the two branches' different barriers, so they are recovered less
    # closely than the threshold.
    least_r = {"transfer.vt_neutral_v": 0.95, "programming.coupling_ratio": 0.85,
               "programming.rate_ref_per_s": 0.85}
    for key, want in truth.items():
        got = dm.values[key].ravel()
        got = np.log(got) if key.endswith("rate_ref_per_s") else got
        r = np.corrcoef(got, want.ravel())[0, 1]
        assert r > least_r[key], (key, r)
    assert float(np.max(dm.rms_decades)) < 0.1
    by_key = {s["key"]: s for s in dm.spread()}
    coupling = truth["programming.coupling_ratio"]
    want_cv = np.std(coupling) / np.mean(coupling)
    assert by_key["programming.coupling_ratio"]["cv"] == pytest.approx(want_cv, abs=0.04)
    assert np.isnan(by_key["transfer.vt_neutral_v"]["cv"])  # a signed threshold has no CV


def test_a_single_device_run_has_no_array_map(tmp_path: Path) -> None:
    with RunStore(tmp_path / "r.db") as store, SimChip() as chip:
        run = run_procedure(chip, store, "switching", {}, progress=False)
        rec, pts = store.get_run(run.run_id), store.points(run.run_id)
    with pytest.raises(ConfigError, match="does not measure every device"):
        fit_devices(rec, pts, load_calibration())
