"""The run store: WAL mode, atomic steps, crash safety with real killed subprocesses, resume."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from neuroflow_hil.characterization.procedures import run_procedure
from neuroflow_hil.characterization.store import Point, RunStore, default_db_path, iter_runs_arg
from neuroflow_hil.driver.errors import ConfigError
from neuroflow_hil.driver.registry import open_chip

REPO = Path(__file__).resolve().parent.parent
CLI = [sys.executable, "-c", "from neuroflow_hil.cli import main; main()"]


def _cli(*args: str, **kw) -> subprocess.Popen:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(
        [*CLI, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=REPO, **kw
    )


def _committed(db: Path, run_id: int) -> set[tuple[int, int, str, int, int, float]]:
    """Points another process can see: exactly the committed ones (WAL readers see commits)."""
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=30)
    try:
        rows = con.execute(
            "SELECT seq, step, series, row, col, y FROM points WHERE run_id = ? AND NOT superseded",
            (run_id,),
        ).fetchall()
    except sqlite3.OperationalError:
        rows = []  # schema not created yet
    finally:
        con.close()
    return set(rows)


def _wait_for_steps(db: Path, run_id: int, proc: subprocess.Popen, steps: int) -> None:
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if db.exists() and len({r[1] for r in _committed(db, run_id)}) >= steps:
            return
        if proc.poll() is not None:
            pytest.fail(f"procedure ended before it could be interrupted: {proc.stderr.read()}")
        time.sleep(0.005)
    pytest.fail("procedure stored no points")


def test_store_is_wal_and_records_metadata(tmp_path: Path) -> None:
    db = tmp_path / "runs.db"
    with RunStore(db) as store:
        run = store.create_run(
            "transfer",
            {"procedure": {"v_max": [10.0]}, "cell": [0, 0]},
            "sim://",
            {"rows": 4},
            3,
            instrument="sim SIM-0",
            firmware_version="fw-1",
            calibration="default",
        )
        assert store.add_step(run, [Point(0, "sweep", 0, 0, -10.0, 1e-9)]) == 1
        assert store.add_step(run, [Point(1, "sweep", 0, 0, -9.9, 2e-9), Point(1, "x", 1, 1, 0, 3e-9)]) == 2
        store.finish(run, "completed")
        rec = store.get_run(run)
        assert (rec.status, rec.n_points, rec.steps_done, rec.total_steps) == ("completed", 3, 2, 3)
        assert (rec.instrument, rec.firmware_version, rec.calibration) == ("sim SIM-0", "fw-1", "default")
        assert rec.ended_at is not None and rec.started_at <= rec.ended_at
        assert [e[1] for e in store.events(run)] == ["started", "completed"]
        pts = store.points(run)
        assert pts.seq.tolist() == [0, 1, 2] and pts.x.tolist() == [-10.0, -9.9, 0.0]
        assert store.integrity_check() == "ok"
    con = sqlite3.connect(db)
    assert con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    con.close()


def test_a_step_is_all_or_nothing(tmp_path: Path) -> None:
    with RunStore(tmp_path / "r.db") as store:
        run = store.create_run("transfer", {}, "sim://", {}, 2)
        store.add_step(run, [Point(0, "sweep", 0, 0, 0.0, 1.0)])
        with pytest.raises(sqlite3.IntegrityError):
            # NOT NULL violation in the second point rolls the whole step back.
            store.add_step(run, [Point(1, "sweep", 0, 0, 1.0, 1.0), Point(1, None, 0, 0, 2.0, 1.0)])  # type: ignore[arg-type]
        assert store.get_run(run).n_points == 1


def test_run_references_and_errors(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    with RunStore(tmp_path / "r.db") as store:
        g = store.new_group_id()
        ids = [store.create_run("width", {}, "sim://", {}, 1, group_id=g) for _ in range(3)]
        assert [r.id for r in iter_runs_arg(store, "1,3")] == [1, 3]
        assert [r.id for r in iter_runs_arg(store, "1-3")] == ids
        assert [r.id for r in iter_runs_arg(store, f"g{g}")] == ids
        with pytest.raises(ConfigError, match="no run 9"):
            list(iter_runs_arg(store, "9"))
        with pytest.raises(ConfigError, match="bad run reference"):
            list(iter_runs_arg(store, "abc"))
    monkeypatch.setenv("NEUROFLOW_DB", str(tmp_path / "env.db"))
    assert default_db_path() == tmp_path / "env.db"
    monkeypatch.delenv("NEUROFLOW_DB")
    monkeypatch.chdir(tmp_path)
    assert default_db_path() == tmp_path / "neuroflow-runs.db"
    (tmp_path / "junk.db").write_bytes(b"not a database at all" * 100)
    with pytest.raises(ConfigError, match="not a usable run database"):
        RunStore(tmp_path / "junk.db")


def test_sigkill_keeps_every_committed_point_and_resume_completes(tmp_path: Path) -> None:
    db = tmp_path / "runs.db"
    cycles, every = 20000, 100
    proc = _cli(
        "characterize",
        "endurance",
        "--chip",
        "sim://?seed=3",
        "--db",
        str(db),
        "--cycles",
        str(cycles),
        "--read-every",
        str(every),
        "--no-progress",
    )
    _wait_for_steps(db, 1, proc, 5)
    seen = _committed(db, 1)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    after = _committed(db, 1)
    assert seen <= after, "a point committed before the kill is gone"
    with RunStore(db) as store:
        assert store.integrity_check() == "ok"
        rec = store.get_run(1)
        assert rec.status == "running" and rec.display_status == "interrupted" and rec.resumable
        stopped_at = store.last_step(1)
    assert 0 < stopped_at < cycles

    done = subprocess.run(
        [*CLI, "characterize", "endurance", "--resume", "1", "--db", str(db), "--no-progress", "--json"],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    final = _committed(db, 1)
    assert after <= final, "resume lost stored points"
    with RunStore(db) as store:
        assert store.integrity_check() == "ok"
        rec = store.get_run(1)
        assert rec.status == "completed"
        assert [e[1] for e in store.events(1)] == ["started", "resumed", "completed"]
        pts = store.points(1)
    keys = list(zip(pts.step.tolist(), pts.series.tolist(), pts.row.tolist(), pts.col.tolist(), strict=True))
    assert len(keys) == len(set(keys)), "a step was stored twice"
    read_cycles = set(pts.step.tolist())
    assert set(range(every, cycles + 1, every)) <= read_cycles  # every k-th cycle read, none missing
    assert 1 in read_cycles and stopped_at + 1 in read_cycles  # first cycle; first after resume
    assert max(read_cycles) == cycles


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_interrupt_marks_run_aborted_and_keeps_points(tmp_path: Path, sig: int) -> None:
    db = tmp_path / "runs.db"
    proc = _cli(
        "characterize",
        "endurance",
        "--chip",
        "sim://?seed=4",
        "--db",
        str(db),
        "--cycles",
        "50000",
        "--read-every",
        "50",
        "--no-progress",
    )
    _wait_for_steps(db, 1, proc, 3)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "aborted: chip left safe; run 1 keeps" in err and "--resume 1" in err
    assert "Traceback" not in err
    with RunStore(db) as store:
        rec = store.get_run(1)
        assert rec.status == "aborted" and rec.error == "interrupted by the user"
        assert rec.n_points >= 3 * 2 * 16 and rec.resumable
        assert store.integrity_check() == "ok"


def test_resume_of_cut_block_supersedes_partial_points(tmp_path: Path) -> None:
    """A block cut short is re-measured from its start; its first points stay in the file."""
    db = tmp_path / "r.db"
    with RunStore(db) as store, open_chip("sim://?seed=2") as chip:
        first = run_procedure(chip, store, "pulse-train", {"n_pulses": 4}, progress=False)
        # Simulate a crash after 3 of 8 steps: a copy of the run with only its first steps.
        run = store.create_run("pulse-train", store.get_run(first.run_id).params, chip.url, {}, 8)
        pts = store.points(first.run_id)
        for k in range(3):
            store.add_step(run, [Point(k, str(pts.series[k]), 0, 0, float(pts.x[k]), float(pts.y[k]))])
        store.finish(run, "failed", "cable pulled")
        resumed = run_procedure(chip, store, "pulse-train", resume=run, progress=False)
        assert resumed.status == "completed"
        rec = store.get_run(run)
        assert rec.n_points == 8 and rec.steps_done == 8
        total = (
            sqlite3.connect(db).execute("SELECT COUNT(*) FROM points WHERE run_id = ?", (run,)).fetchone()[0]
        )
        assert total == 11  # 3 superseded + 8 valid: nothing deleted
        with pytest.raises(ConfigError, match="already completed"):
            run_procedure(chip, store, "pulse-train", resume=run, progress=False)
        with pytest.raises(ConfigError, match="is a pulse-train run"):
            run_procedure(chip, store, "width", resume=run, progress=False)


def test_all_interrupted_then_resumed_completes_the_group(tmp_path: Path) -> None:
    db = tmp_path / "runs.db"
    proc = _cli("characterize", "all", "--chip", "sim://?seed=6", "--db", str(db), "--no-progress")
    _wait_for_steps(db, 7, proc, 10)  # run 7 of the group is the endurance run
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    with RunStore(db) as store:
        runs = store.group_runs(1)
        assert [r.status for r in runs] == ["completed"] * 6 + ["aborted"]
        kept = store.get_run(7).n_points
    done = subprocess.run(
        [*CLI, "characterize", "all", "--resume", "1", "--db", str(db), "--no-progress"],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=300,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert "all targets met: yes" in done.stdout
    with RunStore(db) as store:
        runs = store.group_runs(1)
        assert len(runs) == 9 and {r.status for r in runs} == {"completed"}
        assert [e[1] for e in store.events(7)] == ["started", "aborted", "resumed", "completed"]
        assert store.get_run(7).n_points > kept
        assert store.integrity_check() == "ok"


class _SlowSim:
    """A simulated chip whose reads take a few ms, like a real readout; it records how many
    points another process could see in the store at each read."""

    @staticmethod
    def make(db: Path):  # noqa: ANN205
        from neuroflow_hil.backends.sim import SimChip

        class Slow(SimChip):
            seen: list[int] = []

            def _pulse_and_read(self, amps, widths, vds_v, vgs_v):  # noqa: ANN001, ANN202
                time.sleep(0.003)  # slower than the 1 ms burst gap: no batching
                self.seen.append(len(_committed(db, 1)))
                return super()._pulse_and_read(amps, widths, vds_v, vgs_v)

        return Slow("sim://?seed=1")


def test_steps_of_a_slow_readout_are_committed_one_by_one(tmp_path: Path) -> None:
    db = tmp_path / "r.db"
    chip = _SlowSim.make(db)
    with RunStore(db) as store:
        run_procedure(chip, store, "pulse-train", {"n_pulses": 5}, progress=False)
    # At the n-th read, the n steps before it are already visible to another reader.
    assert chip.seen == list(range(10))


def test_a_burst_of_steps_keeps_every_step_in_order(tmp_path: Path) -> None:
    db = tmp_path / "r.db"
    with RunStore(db) as store, open_chip("sim://?seed=1") as chip:
        run = run_procedure(chip, store, "transfer", {"v_max": "5,10"}, progress=False).run_id
        pts = store.points(run)
    # A sweep returns all its points at once: 201 for +-5 V, 401 for +-10 V in 0.1 V steps.
    assert pts.step.tolist() == list(range(201 + 401)) and pts.seq.tolist() == list(range(602))
    assert pts.x[:3].tolist() == pytest.approx([-5.0, -4.9, -4.8]) and pts.x[201] == pytest.approx(-10.0)


def _flaky_sim(fail_after: int, exc: BaseException):  # noqa: ANN202
    """A simulated chip whose transport breaks (or whose user presses Ctrl-C) after a number
    of reads; it records every return to the safe state."""
    from neuroflow_hil.backends.sim import SimChip

    class Flaky(SimChip):
        reads = 0
        safes = 0

        def _pulse_and_read(self, amps, widths, vds_v, vgs_v):  # noqa: ANN001, ANN202
            self.reads += 1
            if self.reads > fail_after:
                raise exc
            return super()._pulse_and_read(amps, widths, vds_v, vgs_v)

        def _safe(self) -> None:
            self.safes += 1

    return Flaky("sim://?seed=2")


def test_abort_leaves_chip_safe_and_failure_is_recorded_then_resumed(tmp_path: Path) -> None:
    from neuroflow_hil.driver.errors import ChipConnectionError

    with RunStore(tmp_path / "r.db") as store:
        chip = _flaky_sim(7, KeyboardInterrupt())
        with pytest.raises(KeyboardInterrupt) as info:
            run_procedure(chip, store, "variation", {"n_pulses": 8}, progress=False, commit_interval_s=0)
        run = info.value.run_id  # type: ignore[attr-defined]
        assert chip.safes == 1
        rec = store.get_run(run)
        assert (rec.status, rec.error, rec.steps_done) == ("aborted", "interrupted by the user", 7)

        chip = _flaky_sim(3, ChipConnectionError("board stopped answering"))
        with pytest.raises(ChipConnectionError):
            run_procedure(chip, store, "pulse-train", {"n_pulses": 4}, progress=False)
        failed = store.list_runs()[-1]
        assert failed.status == "failed" and "board stopped answering" in failed.error
        assert failed.steps_done == 3 and chip.safes == 1

        with open_chip("sim://?seed=2") as good:
            assert (
                run_procedure(good, store, "pulse-train", resume=failed.id, progress=False).status
                == "completed"
            )
        rec = store.get_run(failed.id)
        assert rec.status == "completed" and rec.steps_done == 8 and rec.error == ""


def test_two_processes_write_one_database_at_once(tmp_path: Path) -> None:
    db = tmp_path / "shared.db"
    RunStore(db).close()  # create the schema first, as the first run on a bench would
    procs = [
        _cli(
            "characterize",
            "endurance",
            "--chip",
            f"sim://?seed={k}",
            "--db",
            str(db),
            "--cycles",
            "3000",
            "--read-every",
            "10",
            "--no-progress",
        )
        for k in (1, 2)
    ]
    for p in procs:
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
    with RunStore(db) as store:
        runs = store.list_runs()
        assert [r.status for r in runs] == ["completed", "completed"]
        assert [r.n_points for r in runs] == [301 * 2 * 16] * 2
        assert store.integrity_check() == "ok"


SMALL = {
    "transfer": {"v_max": "5,7.5", "step_v": 0.5},
    "pulse-train": {"n_pulses": 5},
    "amplitude": {"amplitudes_v": "-6,-9,-12"},
    "width": {"widths_s": "1e-4,1e-3,1e-2"},
    "switching": {"reads_before": 4, "reads_after": 4},
    "endurance": {"cycles": 200, "read_every": 20},
    "retention": {"per_decade": 1, "t_max_s": 1e3},
    "variation": {"n_pulses": 4},
}


@settings(max_examples=24, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(name=st.sampled_from(sorted(SMALL)), cut=st.floats(0.0, 1.0))
def test_resume_after_a_crash_at_any_step_completes_every_procedure(
    tmp_path_factory: pytest.TempPathFactory, name: str, cut: float
) -> None:
    """A crash leaves any prefix of whole steps; resume must end with every step stored once."""
    db = tmp_path_factory.mktemp("resume") / "r.db"
    with RunStore(db) as store, open_chip("sim://?seed=4") as chip:
        full = store.points(run_procedure(chip, store, name, SMALL[name], progress=False).run_id)
        steps = sorted(set(full.step.tolist()))
        keep = steps[: int(len(steps) * cut)]
        rec = store.get_run(1)
        run = store.create_run(name, rec.params, chip.url, rec.chip_info, rec.total_steps)
        for s in keep:
            m = full.step == s
            store.add_step(
                run,
                [
                    Point(s, str(se), int(r), int(c), float(x), float(y))
                    for se, r, c, x, y in zip(
                        full.series[m], full.row[m], full.col[m], full.x[m], full.y[m], strict=True
                    )
                ],
            )
        store.finish(run, "failed", "crash")
        run_procedure(chip, store, name, resume=run, progress=False)
        rec, pts = store.get_run(run), store.points(run)
    assert rec.status == "completed"
    keys = list(zip(pts.step.tolist(), pts.series.tolist(), pts.row.tolist(), pts.col.tolist(), strict=True))
    assert len(keys) == len(set(keys)), "a point is stored twice"
    if name == "endurance":
        # Continues after the last stored read: the read schedule restarts from there.
        assert set(range(20, 201, 20)) <= set(pts.step.tolist()) and max(pts.step) == 200
    else:
        assert sorted(set(pts.step.tolist())) == steps
        assert len(pts) == len(full)
