"""Fit the simulated chip's calibration to measured runs (`neuroflow-hil calibrate`).

Each measured run is replayed, with the same procedure, parameters and cell, on a simulated
chip whose calibration is the candidate; `scipy.optimize.least_squares` moves the candidate's
physical parameters until the replayed currents match the measured ones in log10 (decades),
each run weighted equally whatever its number of points. The replay chip has no noise and no
device-to-device spread, so the objective is smooth and the fit finds the typical device's
parameters; noise and spread keep the values of the starting calibration.

Which parameters are fitted depends on the runs given: transfer sweeps and pulse trains fix
the transfer curve and the programming kinetics, retention runs the retention loss,
endurance runs the wear.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

from neuroflow_hil.backends.sim import SimChip
from neuroflow_hil.characterization.figures import extract
from neuroflow_hil.characterization.procedures import collect_points
from neuroflow_hil.characterization.store import PointArrays, RunRecord
from neuroflow_hil.driver.boards import load_board
from neuroflow_hil.driver.errors import ConfigError
from neuroflow_hil.physics.calibration import Calibration, Noise, Variation

F64 = NDArray[np.float64]
FLOOR_A = 1e-14  # currents are compared in log10 above this


@dataclass(frozen=True)
class FitParam:
    section: str
    name: str
    log: bool  # fitted in log space (positive, spans decades)
    lower: float
    upper: float

    @property
    def key(self) -> str:
        return f"{self.section}.{self.name}"

    def get(self, cal: Calibration) -> float:
        return float(getattr(getattr(cal, self.section), self.name))

    def to_internal(self, v: float) -> float:
        return float(np.log(v)) if self.log else float(v)

    def from_internal(self, u: float) -> float:
        return float(np.exp(u)) if self.log else float(u)


CORE_PARAMS: tuple[FitParam, ...] = (
    FitParam("transfer", "vt_neutral_v", False, -5.0, 5.0),
    FitParam("transfer", "k_a_per_v", True, 1e-10, 1e-4),
    FitParam("transfer", "ss_v", False, 0.2, 10.0),
    FitParam("programming", "coupling_ratio", False, 0.05, 1.0),
    FitParam("programming", "rate_ref_per_s", True, 1e-2, 1e9),
)
#: The tunnelling rates depend on the coupling ratio alpha and the field scales V_s almost only
#: through alpha / V_s, so they can hardly be told apart from currents: by default the field
#: scales stay at the start calibration's values (they are the h-BN barriers') and the coupling
#: ratio is fitted. `--params` can fit them too.
TUNNEL_SCALE = FitParam("programming", "tunnel_scale_v", True, 0.05, 10.0)
TUNNEL_SCALE_POS = FitParam("programming", "tunnel_scale_pos_v", True, 0.05, 10.0)
RATE_POS_SCALE = FitParam("programming", "rate_pos_scale", True, 1e-4, 1e4)
RETENTION_PARAMS = (FitParam("retention", "loss_per_decade", False, 0.0, 0.3),)
ENDURANCE_PARAMS = (FitParam("endurance", "wear_per_decade", False, 0.0, 0.5),)
ALL_PARAMS = (CORE_PARAMS + (TUNNEL_SCALE, TUNNEL_SCALE_POS, RATE_POS_SCALE) + RETENTION_PARAMS
              + ENDURANCE_PARAMS)
FITTABLE = (
    "transfer",
    "pulse-train",
    "amplitude",
    "width",
    "switching",
    "endurance",
    "retention",
    "variation",
)


def quiet(cal: Calibration) -> Calibration:
    """The calibration without noise and without device-to-device spread (the replay chip)."""
    zero_n = {f.name: 0.0 for f in fields(Noise)}
    zero_v = {f.name: 0.0 for f in fields(Variation)}
    return cal.with_params(noise=zero_n, variation=zero_v)


def params_for(procedures: Sequence[str]) -> tuple[FitParam, ...]:
    out = list(CORE_PARAMS)
    if "retention" in procedures:
        out += RETENTION_PARAMS
    if "endurance" in procedures:
        out += ENDURANCE_PARAMS
    return tuple(out)


@dataclass
class Target:
    """One measured run, as the fit sees it."""

    run: RunRecord
    keys: list[tuple[int, str, int, int]]
    log_i: F64
    points: PointArrays

    @property
    def label(self) -> str:
        return f"run {self.run.id} {self.run.procedure}"


def make_target(rec: RunRecord, pts: PointArrays) -> Target:
    if rec.procedure not in FITTABLE:
        raise ConfigError(f"run {rec.id}: procedure {rec.procedure!r} cannot be fitted")
    if len(pts) == 0:
        raise ConfigError(f"run {rec.id} has no points to fit")
    keys = list(zip(pts.step.tolist(), pts.series.tolist(), pts.row.tolist(), pts.col.tolist(), strict=True))
    return Target(rec, keys, np.log10(np.maximum(pts.y, FLOOR_A)), pts)


def _replay_points(cal: Calibration, target: Target, board_name: str) -> list:
    """The target's procedure replayed on a simulated chip with `cal`: its points."""
    rec = target.run
    rows = int(rec.chip_info.get("rows", 4))
    cols = int(rec.chip_info.get("cols", 4))
    chip = SimChip(board=load_board(board_name), calibration=cal, rows=rows, cols=cols)
    with chip:
        cell = tuple(rec.params.get("cell", [0, 0]))
        return collect_points(chip, rec.procedure, rec.params["procedure"], cell)  # type: ignore[arg-type]


def _replay(cal: Calibration, target: Target, board_name: str) -> F64:
    """log10 I of the target's points, replayed on a simulated chip with `cal`."""
    model = {(p.step, p.series, p.row, p.col): p.y for p in _replay_points(cal, target, board_name)}
    out = np.array([model.get(k, np.nan) for k in target.keys], dtype=np.float64)
    return np.log10(np.maximum(out, FLOOR_A))


#: The figure of each procedure compared between the measured run and the fitted model.
HEADLINE = {
    "transfer": "memory_window_v",
    "pulse-train": "g_after_potentiation_s",
    "amplitude": "delta_g_max_s",
    "width": "delta_g_max_s",
    "switching": "delta_ids_a",
    "endurance": "on_off_ratio_min",
    "retention": "on_off_ratio_at_t_max",
    "variation": "mean_g_s",
}


@dataclass
class TargetQuality:
    label: str
    points: int
    rms_decades: float
    max_decades: float
    r2_log: float
    figure: str = ""
    measured: float | None = None
    model: float | None = None

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass
class FitResult:
    calibration: Calibration
    start: Calibration
    params: dict[str, tuple[float, float]]  # key -> (start, fitted)
    quality: list[TargetQuality]
    cost: float
    evaluations: int
    success: bool
    message: str


def quality(cal: Calibration, targets: Sequence[Target], board_name: str = "sim") -> list[TargetQuality]:
    out = []
    for t in targets:
        pts = _replay_points(quiet(cal), t, board_name)
        by_key = {(p.step, p.series, p.row, p.col): p.y for p in pts}
        model = np.log10(np.maximum(np.array([by_key.get(k, np.nan) for k in t.keys]), FLOOR_A))
        figure, measured, modelled = _headline(t, pts)
        ok = np.isfinite(model)
        r = model[ok] - t.log_i[ok]
        ss_tot = float(np.sum((t.log_i[ok] - t.log_i[ok].mean()) ** 2))
        out.append(
            TargetQuality(
                t.label,
                int(ok.sum()),
                float(np.sqrt(np.mean(r**2))) if r.size else float("nan"),
                float(np.max(np.abs(r))) if r.size else float("nan"),
                1.0 - float(np.sum(r**2)) / ss_tot if ss_tot > 0 else float("nan"),
                figure,
                measured,
                modelled,
            )
        )
    return out


def _headline(t: Target, model_points: list) -> tuple[str, float | None, float | None]:
    key = HEADLINE.get(t.run.procedure, "")
    rows = [(n, p.step, p.series, p.row, p.col, p.x, p.y, 0.0) for n, p in enumerate(model_points)]
    measured = extract(t.run, t.points).get(key)
    modelled = extract(t.run, PointArrays(rows)).get(key)
    if isinstance(measured, list):  # a curve: compare its last value
        measured = measured[-1] if measured else None
        modelled = modelled[-1] if modelled else None
    return key, measured, modelled


def fit_calibration(
    targets: Sequence[Target],
    start: Calibration,
    params: Sequence[FitParam] | None = None,
    board_name: str = "sim",
    max_evaluations: int = 400,
    progress: Callable[[int, float], None] | None = None,
) -> FitResult:
    """Least-squares fit of `params` (default: those the targets inform) starting at `start`."""
    if not targets:
        raise ConfigError("no runs to fit")
    params = tuple(params) if params is not None else params_for([t.run.procedure for t in targets])
    u0 = np.array([p.to_internal(p.get(start)) for p in params])
    lo = np.array([p.to_internal(max(p.lower, 1e-300)) if p.log else p.lower for p in params])
    hi = np.array([p.to_internal(p.upper) for p in params])
    u0 = np.clip(u0, lo + 1e-9, hi - 1e-9)
    weights = [1.0 / np.sqrt(len(t.keys)) for t in targets]
    calls = {"n": 0}

    def candidate(u: F64) -> Calibration:
        changes: dict[str, dict[str, float]] = {}
        for p, v in zip(params, u, strict=True):
            changes.setdefault(p.section, {})[p.name] = p.from_internal(float(v))
        return start.with_params(**changes)

    def residuals(u: F64) -> F64:
        cal = quiet(candidate(u))
        parts = []
        for t, w in zip(targets, weights, strict=True):
            r = _replay(cal, t, board_name) - t.log_i
            parts.append(w * np.where(np.isfinite(r), r, 3.0))
        res = np.concatenate(parts)
        calls["n"] += 1
        if progress is not None:
            progress(calls["n"], float(0.5 * np.sum(res**2)))
        return res

    sol = least_squares(
        residuals,
        u0,
        bounds=(lo, hi),
        x_scale="jac",
        diff_step=1e-3,
        max_nfev=max_evaluations,
        xtol=1e-6,
        ftol=1e-8,
    )
    fitted = candidate(sol.x)
    fitted = Calibration(
        name="fitted",
        description=(
            "Fitted by neuroflow-hil calibrate to runs "
            + ", ".join(str(t.run.id) for t in targets)
            + f" (start: {start.name})"
        ),
        programming=fitted.programming,
        transfer=fitted.transfer,
        retention=fitted.retention,
        endurance=fitted.endurance,
        variation=fitted.variation,
        noise=fitted.noise,
    )
    return FitResult(
        calibration=fitted,
        start=start,
        params={p.key: (p.get(start), p.get(fitted)) for p in params},
        quality=quality(fitted, targets, board_name),
        cost=float(sol.cost),
        evaluations=calls["n"],
        success=bool(sol.success),
        message=str(sol.message),
    )
