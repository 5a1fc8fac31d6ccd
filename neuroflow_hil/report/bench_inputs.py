"""Benchmark JSON files, as the report reads them.

Three shapes are accepted, each as the project's own tools write it:
- `neuroflow-hil bench --json` (one source): a document with `engines`;
- `scripts/bench_scenes.py --out FILE` (the four synthetic scenes): `scenes` and a `summary`
  whose `targets` are the suite's targets;
- `scripts/bench_real.py --out FILE` (real sequences): `sequences`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from neuroflow_hil.driver.errors import ConfigError


@dataclass(frozen=True)
class Verdict:
    """One benchmark target: its name, the measured value and limit as text, met or not."""

    name: str
    value: str
    limit: str
    met: bool


@dataclass
class BenchDoc:
    path: Path
    kind: str  # "bench", "scenes" or "real"
    scenes: dict[str, dict[str, Any]]  # scene name -> one `bench` result (with "engines")
    targets: list[Verdict] = field(default_factory=list)


def scene_name(result: dict[str, Any], fallback: str) -> str:
    src = str(result.get("source", fallback))
    return src.split(":", 1)[1].split("?", 1)[0] if src.startswith("synthetic:") else fallback


def _text(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, dict):
        return ", ".join(f"{k}: {_text(x)}" for k, x in v.items())
    return "" if v is None else str(v)


def verdicts(targets: dict[str, Any], prefix: str = "") -> list[Verdict]:
    """Flatten a `targets` mapping ({name: {value, limit, met}}, or nested per engine)."""
    out: list[Verdict] = []
    for name, t in targets.items():
        if not isinstance(t, dict):
            continue
        if "met" not in t:  # one level down: per engine
            out += verdicts(t, f"{prefix}{name} ")
            continue
        met = t["met"]
        if isinstance(met, dict):  # per-case verdicts with an overall one
            ok = bool(t.get("all_met", all(met.values())))
            value = ", ".join(f"{k}: {'met' if v else 'not met'}" for k, v in met.items())
        else:
            ok, value = bool(met), _text(t.get("value"))
        limit = _text(t.get("limit"))
        out.append(Verdict(prefix + name, value, limit, ok))
    return out


def _check_result(result: Any, where: str) -> dict[str, Any]:
    if not isinstance(result, dict) or not isinstance(result.get("engines"), dict):
        raise ConfigError(f"{where}: not a bench result (no engines)")
    return result


def load_bench(path: str | Path) -> BenchDoc:
    """Read one benchmark JSON file; a clear error for anything else."""
    p = Path(path)
    try:
        doc = json.loads(p.read_text())
    except FileNotFoundError:
        raise ConfigError(f"bench file not found: {p}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{p}: not a JSON file ({exc})") from None
    if not isinstance(doc, dict):
        raise ConfigError(f"{p}: not a bench result (a JSON object is expected)")
    if "engines" in doc:
        result = _check_result(doc, str(p))
        name = scene_name(result, p.stem)
        return BenchDoc(p, "bench", {name: result}, verdicts(result.get("targets", {})))
    for key, kind in (("scenes", "scenes"), ("sequences", "real")):
        if isinstance(doc.get(key), dict):
            scenes = {str(k): _check_result(v, f"{p}: {key}.{k}") for k, v in doc[key].items()}
            if not scenes:
                raise ConfigError(f"{p}: holds no {key}")
            summary = doc.get("summary", {})
            targets = summary.get("targets") if isinstance(summary, dict) else None
            if isinstance(targets, dict):
                found = verdicts(targets)
            else:
                found = [v for n, r in scenes.items() for v in verdicts(r.get("targets", {}), f"{n} ")]
            return BenchDoc(p, kind, scenes, found)
    raise ConfigError(
        f"{p}: not a bench result; give the JSON of `neuroflow-hil bench --json`, "
        "`scripts/bench_scenes.py --out` or `scripts/bench_real.py --out`"
    )
