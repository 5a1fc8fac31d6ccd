"""`neuroflow-hil report`: each section from a store and bench files made here, a store with only
some procedures, the page in Debian's chromium (Selenium), and the PDF rasterised by pdftoppm."""

from __future__ import annotations

import base64
import io
import json
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from browser import NEEDS_BROWSER, headless_chromium
from click.testing import CliRunner
from PIL import Image

from neuroflow_hil.backends.sim import SimChip
from neuroflow_hil.characterization.figures import check_targets, extract
from neuroflow_hil.characterization.procedures import ALL_SEQUENCE, run_procedure
from neuroflow_hil.characterization.store import RunStore
from neuroflow_hil.cli import cli
from neuroflow_hil.driver.errors import ConfigError
from neuroflow_hil.physics.calibration import load_calibration
from neuroflow_hil.report.bench_inputs import load_bench
from neuroflow_hil.report.render import render_html
from neuroflow_hil.report.sections import build_report, run_command, select_runs

REPO = Path(__file__).resolve().parent.parent
PDFTOPPM = shutil.which("pdftoppm")


def _png_size(uri: str) -> tuple[int, int]:
    assert uri.startswith("data:image/png;base64,")
    return Image.open(io.BytesIO(base64.b64decode(uri.split(",", 1)[1]))).size


@pytest.fixture(scope="module")
def full_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The whole Fig. 2 group, plus one switching run with a weak pulse that misses its target."""
    db = tmp_path_factory.mktemp("report") / "runs.db"
    with RunStore(db) as store, SimChip("sim://?seed=4") as chip:
        group = store.new_group_id()
        for name, given in ALL_SEQUENCE:
            run_procedure(chip, store, name, dict(given), group_id=group, progress=False)
        run_procedure(chip, store, "switching", {"amplitude_v": -6.0}, group_id=group, progress=False)
    return db


@pytest.fixture(scope="module")
def bench_files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A `bench --json` file and a `scripts/bench_scenes.py --out` file, made by the tools."""
    out = tmp_path_factory.mktemp("bench")
    one = out / "vehicle.json"
    res = CliRunner().invoke(
        cli,
        ["bench", "--source", "synthetic:vehicle", "--flow", "farneback", "--frames", "4", "--json"],
    )
    assert res.exit_code == 0, res.output
    one.write_text(res.output[res.output.index("{") :])
    scenes = out / "scenes.json"
    done = subprocess.run(
        [sys.executable, "scripts/bench_scenes.py", "--frames", "4", "--flow", "dis-ultrafast",
         "--out", str(scenes)],
        cwd=REPO, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    return {"bench": one, "scenes": scenes}


def _report(db: Path, bench: list[Path]):  # noqa: ANN202
    with RunStore(db, must_exist=True) as store:
        runs = [(r, store.points(r.id)) for r in select_runs(store, None)]
    docs = [load_bench(p) for p in bench]
    return runs, build_report(db, runs, load_calibration(), "built-in", docs)


def test_every_section_from_a_full_store_and_two_bench_files(full_db: Path, bench_files: dict) -> None:
    runs, rep = _report(full_db, [bench_files["bench"], bench_files["scenes"]])
    assert rep.missing == {}
    # Identity: the chip, every run with a command that names the run's database.
    ident = rep.identity
    assert [c["url"] for c in ident["chips"]] == ["sim://?seed=4"]
    assert ident["chips"][0]["serial"] and ident["chips"][0]["limits"]["vgs_max_abs_v"] == 15.0
    assert [r["id"] for r in ident["runs"]] == [r.id for r, _ in runs] == list(range(1, 11))
    assert all(f"--db {full_db}" in r["command"] for r in ident["runs"])
    # (the replay is one typical device: a run over the whole array shows the spread too)
    assert len(ident["fit_quality"]) == 10 and all(q["rms_decades"] < 1.0 for q in ident["fit_quality"])
    # Fig. 2: one drawn panel per run, and the checks as the store's own figures give them.
    fig2 = rep.fig2
    assert [p["run"] for p in fig2["panels"]] == [r.id for r, _ in runs]
    assert all(p["image"] and _png_size(p["image"])[0] > 200 for p in fig2["panels"])
    expected = [(r.id, c.figure, c.ok) for r, p in runs for c in check_targets(r, extract(r, p))]
    assert [(c["run"], c["figure"], c["ok"]) for c in fig2["checks"]] == expected
    assert (10, "2e", False) in expected and fig2["all_met"] is False
    assert all(c["seed"] and c["tolerance"] for c in fig2["checks"])
    assert fig2["not_measured"] == ""
    # Array map: the 4x4 variation run, every device fitted.
    amap = rep.array_map
    assert amap["run"] == 9 and amap["shape"] == "4×4" and _png_size(amap["image"])[0] > 400
    assert {s["key"] for s in amap["spread"]} == {
        "transfer.vt_neutral_v",
        "programming.coupling_ratio",
        "programming.rate_ref_per_s",
    }
    assert amap["rms_max"] < 0.5
    # Benchmark: one table per file, a row per scene and engine, the seed's values beside.
    bench = rep.benchmark
    one, four = bench["tables"]
    assert [(r["scene"], r["engine"]) for r in one["speed"]] == [("vehicle", "farneback")]
    assert one["speed"][0]["paper_inference"] == "13.0 %"
    assert [r["scene"] for r in four["speed"]] == ["vehicle", "uav", "pingpong", "grasp"]
    assert four["targets"] and {t["name"] for t in four["targets"]} >= {"cue_ms_vehicle", "no_false_rois"}
    vehicle_fb = json.loads(bench_files["bench"].read_text())["engines"]["farneback"]
    pvm = {row["what"].split(" (")[0]: row for row in bench["paper_vs_measured"]}
    assert pvm["vehicle inference, Farneback"]["measured"] == f"{100 * vehicle_fb['inference_ratio']:.1f} %"
    assert pvm["vehicle inference, GMFlow"]["measured"] == "not run"
    assert bench["scatter"] and _png_size(bench["scatter"])[0] > 200
    html = render_html(rep)
    assert html.count('data-kind="fig2"') == len(expected)
    assert html.count("<img ") == len(runs) + 2  # panels, heat maps, scatter


def test_a_store_with_only_some_procedures(tmp_path: Path) -> None:
    db = tmp_path / "some.db"
    with RunStore(db) as store, SimChip() as chip:
        run_procedure(chip, store, "transfer", {"v_max": "10"}, progress=False)
        run_procedure(chip, store, "switching", {}, progress=False)
        # An aborted run with no points: listed, but no empty plot.
        empty = store.create_run("retention", {"procedure": {}, "cell": [0, 0]}, "sim://", {}, 10)
        store.finish(empty, "aborted")
    runs, rep = _report(db, [])
    assert [r.procedure for r, _ in runs] == ["transfer", "switching", "retention"]
    assert rep.array_map is None and rep.benchmark is None
    assert "characterize variation --db" in rep.missing["array_map"] and str(db) in rep.missing["array_map"]
    assert "--bench FILE.json" in rep.missing["benchmark"]
    panels = {p["procedure"]: p for p in rep.fig2["panels"]}
    assert panels["transfer"]["image"] and panels["switching"]["image"]
    assert panels["retention"]["image"] is None and "too few points" in panels["retention"]["why_no_image"]
    assert "pulse-train" in rep.fig2["not_measured"] and "endurance" in rep.fig2["not_measured"]
    assert [c["figure"] for c in rep.fig2["checks"]] == ["2b", "2e"]
    html = render_html(rep)
    assert html.count("<img ") == 2
    assert 'data-missing="array_map"' in html and 'data-missing="benchmark"' in html


def test_an_empty_store_reports_what_would_fill_every_section(tmp_path: Path) -> None:
    db = tmp_path / "empty.db"
    RunStore(db).close()
    _, rep = _report(db, [])
    assert set(rep.missing) == {"fig2", "array_map", "benchmark"}
    assert "characterize all --db" in rep.missing["fig2"]
    assert "<img " not in render_html(rep)


def test_the_run_command_measures_the_same_run_again(full_db: Path, tmp_path: Path) -> None:
    with RunStore(full_db, must_exist=True) as store:
        rec = store.get_run(10)
        cmd = run_command(rec, str(tmp_path / "again.db"))
    assert "--amplitude-v -6" in cmd
    res = CliRunner().invoke(cli, [*shlex.split(cmd)[1:], "--no-progress"])
    assert res.exit_code == 0, res.output
    with RunStore(tmp_path / "again.db", must_exist=True) as store:
        again = store.get_run(1)
    assert again.params == rec.params


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (None, "bench file not found"),
        ("not json", "not a JSON file"),
        ("[1, 2]", "a JSON object is expected"),
        ('{"frames": 3}', "not a bench result; give the JSON of"),
        ('{"scenes": {"vehicle": {"frames": 3}}}', "scenes.vehicle: not a bench result (no engines)"),
    ],
)
def test_a_bad_bench_file_is_one_error_line(tmp_path: Path, content: str | None, message: str) -> None:
    bad = tmp_path / "bad.json"
    if content is not None:
        bad.write_text(content)
    with pytest.raises(ConfigError, match="bad.json"):
        load_bench(bad)
    RunStore(tmp_path / "r.db").close()
    res = CliRunner().invoke(cli, ["report", "--db", str(tmp_path / "r.db"), "--bench", str(bad), "-o",
                                   str(tmp_path / "r.html")])  # fmt: skip
    assert res.exit_code == 2 and res.output.startswith("error:") and message in res.output
    assert not (tmp_path / "r.html").exists()


def test_report_on_a_missing_database_creates_nothing(tmp_path: Path) -> None:
    res = CliRunner().invoke(cli, ["report", "--db", str(tmp_path / "no.db"), "-o", str(tmp_path / "r.html")])
    assert res.exit_code == 2 and f"run database not found: {tmp_path / 'no.db'}" in res.output
    assert list(tmp_path.iterdir()) == []


@pytest.fixture(scope="module")
def html_report(full_db: Path, bench_files: dict, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("html") / "report.html"
    res = CliRunner().invoke(
        cli,
        ["report", "--db", str(full_db), "--bench", str(bench_files["scenes"]), "--bench",
         str(bench_files["bench"]), "-o", str(out), "--no-progress"],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    return out


@NEEDS_BROWSER
def test_the_page_in_a_headless_browser(
    html_report: Path, full_db: Path, bench_files: dict, tmp_path: Path
) -> None:
    from selenium.webdriver.common.by import By

    with headless_chromium(tmp_path / "profile", (1300, 1000)) as driver:
        driver.set_page_load_timeout(60)
        driver.get(html_report.resolve().as_uri())
        assert driver.title == "neuroflow-hil reproduction report"
        for section in ("identity", "fig2", "array", "bench"):
            assert driver.find_element(By.ID, section).is_displayed()
        imgs = driver.find_elements(By.TAG_NAME, "img")
        assert len(imgs) == 10 + 2
        loaded = "return arguments[0].complete && arguments[0].naturalWidth"
        widths = [driver.execute_script(loaded, i) for i in imgs]
        assert all(w and w > 0 for w in widths), widths
        cells = driver.find_elements(By.CSS_SELECTOR, "td.verdict")
        shown = {}
        for c in cells:
            kind = c.get_attribute("data-kind")
            where = ("data-run", "data-figure") if kind == "fig2" else ("data-file", "data-target")
            key = (kind, *map(c.get_attribute, where))
            assert key not in shown, key  # one verdict cell per check
            shown[key] = (c.get_attribute("data-met"), c.text, "notmet" in c.get_attribute("class").split())
        logs = driver.get_log("browser")
    assert not [e for e in logs if e["level"] == "SEVERE"], logs
    # The met / not met cells match the data: the Fig. 2 checks recomputed from the store...
    with RunStore(full_db, must_exist=True) as store:
        want = {
            ("fig2", str(rec.id), c.figure): c.ok
            for rec in store.list_runs()
            for c in check_targets(rec, extract(rec, store.points(rec.id)))
        }
    assert {k for k in shown if k[0] == "fig2"} == set(want)
    for key, met in want.items():
        assert shown[key] == ("true" if met else "false", "met" if met else "not met", not met), key
    assert shown[("fig2", "10", "2e")][0] == "false"
    # ... and the bench targets as the bench file states them.
    scenes = bench_files["scenes"].name
    suite = json.loads(bench_files["scenes"].read_text())["summary"]["targets"]
    assert {k[2] for k in shown if k[:2] == ("bench", scenes)} == set(suite)
    for name, t in suite.items():
        met = t.get("all_met", t["met"]) if isinstance(t["met"], dict) else t["met"]
        want_cell = ("true" if met else "false", "met" if met else "not met", not met)
        assert shown[("bench", scenes, name)] == want_cell, name


@NEEDS_BROWSER
@pytest.mark.skipif(PDFTOPPM is None, reason="pdftoppm (poppler-utils; make system-deps installs it)")
def test_the_pdf_has_non_blank_pages(html_report: Path, tmp_path: Path) -> None:
    from neuroflow_hil.report.pdf import print_pdf

    pdf = print_pdf(html_report, tmp_path / "report.pdf")
    assert pdf.read_bytes()[:5] == b"%PDF-"
    subprocess.run([PDFTOPPM, "-png", "-r", "40", str(pdf), str(tmp_path / "page")], check=True, timeout=120)
    pages = sorted(tmp_path.glob("page-*.png"))
    assert len(pages) >= 3
    for page in pages:
        gray = np.asarray(Image.open(page).convert("L"), dtype=np.float64)
        ink = float(np.mean(gray < 200))
        assert ink > 0.01, f"{page.name}: {ink:.4f} of the page is ink"


def test_pdf_without_a_browser_is_a_clear_error(
    html_report: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("NEUROFLOW_HIL_CHROMIUM", str(tmp_path / "no-such-browser"))
    res = CliRunner().invoke(cli, ["report", "--db", str(tmp_path / "x.db"), "-o", str(tmp_path / "r.html")])
    assert res.exit_code == 2  # the database is checked first
    db = tmp_path / "r.db"
    RunStore(db).close()
    res = CliRunner().invoke(
        cli, ["report", "--db", str(db), "-o", str(tmp_path / "r.html"), "--pdf", str(tmp_path / "r.pdf")]
    )
    assert res.exit_code == 2 and "--pdf needs Chromium" in res.output and "Traceback" not in res.output
    assert (tmp_path / "r.html").is_file() and not (tmp_path / "r.pdf").exists()
