"""The run store: every characterisation run and every measured point, in one SQLite file.

The file is in WAL mode and each procedure step is written in its own small transaction as
soon as it is measured, so a run killed at any instant (even with SIGKILL) keeps every step
committed before the kill, and other processes can read a run while it is still going.
A step is atomic: either all of its points are stored or none, which is what lets
`--resume` continue from the first step that is missing.

Default location: `$NEUROFLOW_DB` if set, else `./neuroflow-runs.db`; `--db` overrides both.
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import sqlite3
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from neuroflow_hil.driver.errors import ConfigError

DEFAULT_DB_NAME = "neuroflow-runs.db"
DB_ENV = "NEUROFLOW_DB"
STATUSES = ("running", "completed", "aborted", "failed")
SCHEMA_VERSION = 1

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (
    key   TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS runs (
    id                INTEGER PRIMARY KEY AUTOINCREMENT,
    procedure         TEXT NOT NULL,
    params            TEXT NOT NULL,          -- JSON
    chip_url          TEXT NOT NULL,
    chip_info         TEXT NOT NULL,          -- JSON (ChipInfo.as_dict)
    instrument        TEXT NOT NULL DEFAULT '',
    firmware_version  TEXT NOT NULL DEFAULT '',
    calibration       TEXT NOT NULL DEFAULT '',
    software_version  TEXT NOT NULL DEFAULT '',
    total_steps       INTEGER NOT NULL,
    started_at        TEXT NOT NULL,
    ended_at          TEXT,
    status            TEXT NOT NULL CHECK (status IN ('running','completed','aborted','failed')),
    error             TEXT NOT NULL DEFAULT '',
    host              TEXT NOT NULL DEFAULT '',
    pid               INTEGER NOT NULL DEFAULT 0,
    group_id          INTEGER                 -- runs started together by `characterize all`
);
CREATE TABLE IF NOT EXISTS points (
    run_id  INTEGER NOT NULL REFERENCES runs(id) ON DELETE CASCADE,
    seq     INTEGER NOT NULL,                 -- order of measurement within the run
    step    INTEGER NOT NULL,                 -- procedure step (the unit of resume)
    series  TEXT NOT NULL,                    -- e.g. 'sweep', 'high', 'low', 'before', 'after'
    row     INTEGER NOT NULL,
    col     INTEGER NOT NULL,
    x       REAL NOT NULL,                    -- the procedure's independent variable
    y       REAL NOT NULL,                    -- measured drain current I_ds (A)
    t_wall  REAL NOT NULL,                    -- host time of the measurement (Unix s)
    superseded INTEGER NOT NULL DEFAULT 0,    -- 1: part of a step block re-measured on resume
    PRIMARY KEY (run_id, seq)
);
CREATE INDEX IF NOT EXISTS points_step ON points (run_id, step);
CREATE TABLE IF NOT EXISTS events (
    run_id  INTEGER NOT NULL REFERENCES runs(id) ON DELETE CASCADE,
    at      TEXT NOT NULL,
    event   TEXT NOT NULL,                    -- started, resumed, completed, aborted, failed
    detail  TEXT NOT NULL DEFAULT ''
);
"""


_critical = 0  # depth of deferred_signals() blocks
_interrupt_pending = False


def interrupt_handler(signum: int, frame: object) -> None:
    """SIGINT/SIGTERM handler: KeyboardInterrupt now, or when the current store write ends."""
    global _interrupt_pending
    if _critical:
        _interrupt_pending = True
        return
    raise KeyboardInterrupt


@contextlib.contextmanager
def deferred_signals() -> Iterator[None]:
    """Hold an interrupt (with `interrupt_handler` installed) until the block is done, so a
    write is never cut in half, its transaction committed but its bookkeeping not."""
    global _critical, _interrupt_pending
    _critical += 1
    try:
        yield
    finally:
        _critical -= 1
        if not _critical and _interrupt_pending:
            _interrupt_pending = False
            raise KeyboardInterrupt


def default_db_path() -> Path:
    """`$NEUROFLOW_DB`, else `neuroflow-runs.db` in the current directory."""
    env = os.environ.get(DB_ENV)
    return Path(env).expanduser() if env else Path.cwd() / DEFAULT_DB_NAME


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="milliseconds")


@dataclass(frozen=True)
class Point:
    """One measured value: I_ds of cell (row, col) at independent variable `x`."""

    step: int
    series: str
    row: int
    col: int
    x: float
    y: float


@dataclass(frozen=True)
class RunRecord:
    id: int
    procedure: str
    params: dict[str, Any]
    chip_url: str
    chip_info: dict[str, Any]
    instrument: str
    firmware_version: str
    calibration: str
    software_version: str
    total_steps: int
    started_at: str
    ended_at: str | None
    status: str
    error: str
    host: str
    pid: int
    group_id: int | None
    n_points: int
    steps_done: int

    @property
    def stale(self) -> bool:
        """A 'running' run whose process is gone (killed, crashed, power lost)."""
        if self.status != "running":
            return False
        if self.host != socket.gethostname():
            return False  # cannot tell from here; trust the record
        return not _pid_alive(self.pid)

    @property
    def display_status(self) -> str:
        return "interrupted" if self.stale else self.status

    @property
    def resumable(self) -> bool:
        return self.status in ("aborted", "failed") or self.stale

    def as_dict(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "procedure": self.procedure,
            "params": self.params,
            "chip_url": self.chip_url,
            "chip_info": self.chip_info,
            "instrument": self.instrument,
            "firmware_version": self.firmware_version,
            "calibration": self.calibration,
            "software_version": self.software_version,
            "total_steps": self.total_steps,
            "steps_done": self.steps_done,
            "n_points": self.n_points,
            "started_at": self.started_at,
            "ended_at": self.ended_at,
            "status": self.display_status,
            "error": self.error,
            "group_id": self.group_id,
        }


def _pid_alive(pid: int) -> bool:
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    # A zombie (killed child not yet reaped) is not running the measurement any more.
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return True


class PointArrays:
    """A run's points as columns (numpy arrays), in measurement order."""

    def __init__(self, rows: list[tuple]) -> None:
        cols = list(zip(*rows, strict=True)) if rows else [()] * 8
        self.seq = np.asarray(cols[0], dtype=np.int64)
        self.step = np.asarray(cols[1], dtype=np.int64)
        self.series = np.asarray(cols[2], dtype=object)
        self.row = np.asarray(cols[3], dtype=np.int64)
        self.col = np.asarray(cols[4], dtype=np.int64)
        self.x = np.asarray(cols[5], dtype=np.float64)
        self.y = np.asarray(cols[6], dtype=np.float64)
        self.t_wall = np.asarray(cols[7], dtype=np.float64)

    def __len__(self) -> int:
        return int(self.seq.size)

    def where(self, series: str | None = None, cell: tuple[int, int] | None = None) -> NDArray[np.bool_]:
        m = np.ones(len(self), dtype=bool)
        if series is not None:
            m &= self.series == series
        if cell is not None:
            m &= (self.row == cell[0]) & (self.col == cell[1])
        return m

    def xy(
        self, series: str | None = None, cell: tuple[int, int] | None = None
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        m = self.where(series, cell)
        return self.x[m], self.y[m]

    def series_names(self) -> list[str]:
        return list(dict.fromkeys(self.series.tolist()))

    def cells(self) -> list[tuple[int, int]]:
        return sorted(set(zip(self.row.tolist(), self.col.tolist(), strict=True)))


class RunStore:
    """One SQLite run database. Safe to open from several processes at once."""

    def __init__(self, path: str | Path | None = None, *, must_exist: bool = False) -> None:
        """Open (and create, unless `must_exist`) the run database at `path`.

        Read-only commands pass `must_exist=True`: a mistyped path is then an error naming
        the file, instead of a new empty database left behind.
        """
        self.path = Path(path).expanduser() if path else default_db_path()
        if self.path.is_dir():
            raise ConfigError(f"run database {self.path} is a directory")
        if must_exist and not self.path.is_file():
            raise ConfigError(
                f"run database not found: {self.path} (give --db the file `characterize` wrote)"
            )
        if not self.path.parent.is_dir():
            raise ConfigError(f"folder for the run database does not exist: {self.path.parent}")
        try:
            self._db = self._connect_existing() if must_exist else self._connect_creating()
        except sqlite3.DatabaseError as exc:
            raise ConfigError(f"{self.path}: not a usable run database: {exc}") from None
        self._seq: dict[int, int] = {}

    def _connect_creating(self) -> sqlite3.Connection:
        # Autocommit mode: every transaction is an explicit BEGIN ... COMMIT below.
        db = sqlite3.connect(str(self.path), isolation_level=None, timeout=30.0)
        db.execute("PRAGMA busy_timeout = 30000")
        mode = db.execute("PRAGMA journal_mode = WAL").fetchone()[0]
        if mode.lower() != "wal":
            db.close()
            raise ConfigError(f"{self.path}: the file system does not support SQLite WAL mode")
        # FULL: each committed step survives power loss too, not only a killed process.
        db.execute("PRAGMA synchronous = FULL")
        db.execute("PRAGMA foreign_keys = ON")
        db.executescript(_SCHEMA)
        db.execute(
            "INSERT OR IGNORE INTO meta (key, value) VALUES ('schema_version', ?)",
            (str(SCHEMA_VERSION),),
        )
        return db

    def _connect_existing(self) -> sqlite3.Connection:
        # mode=rw: SQLite never creates the file; the schema is checked, not written.
        uri = self.path.resolve().as_uri() + "?mode=rw"
        db = sqlite3.connect(uri, uri=True, isolation_level=None, timeout=30.0)
        db.execute("PRAGMA busy_timeout = 30000")
        db.execute("PRAGMA foreign_keys = ON")
        tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        if not {"meta", "runs", "points", "events"} <= tables:
            db.close()
            raise ConfigError(f"{self.path}: not a run database (no runs table)")
        return db

    # ----- writing ------------------------------------------------------------------------
    def create_run(
        self,
        procedure: str,
        params: dict[str, Any],
        chip_url: str,
        chip_info: dict[str, Any],
        total_steps: int,
        instrument: str = "",
        firmware_version: str = "",
        calibration: str = "",
        software_version: str = "",
        group_id: int | None = None,
    ) -> int:
        with self._transaction() as db:
            cur = db.execute(
                "INSERT INTO runs (procedure, params, chip_url, chip_info, instrument,"
                " firmware_version, calibration, software_version, total_steps, started_at,"
                " status, host, pid, group_id)"
                " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, 'running', ?, ?, ?)",
                (
                    procedure,
                    json.dumps(params, sort_keys=True),
                    chip_url,
                    json.dumps(chip_info, sort_keys=True, default=str),
                    instrument,
                    firmware_version,
                    calibration,
                    software_version,
                    int(total_steps),
                    _now(),
                    socket.gethostname(),
                    os.getpid(),
                    group_id,
                ),
            )
            run_id = int(cur.lastrowid)
            db.execute(
                "INSERT INTO events (run_id, at, event, detail) VALUES (?, ?, 'started', ?)",
                (run_id, _now(), chip_url),
            )
        self._seq[run_id] = 0
        return run_id

    def add_step(self, run_id: int, points: Iterable[Point]) -> int:
        """Store all points of one step in one transaction; returns how many were stored."""
        return self.add_steps(run_id, [points])

    def add_steps(self, run_id: int, steps: Iterable[Iterable[Point]]) -> int:
        """Store whole steps in one transaction (all or none); returns how many points."""
        with deferred_signals():
            return self._add_steps(run_id, steps)

    def _add_steps(self, run_id: int, steps: Iterable[Iterable[Point]]) -> int:
        seq = self._next_seq(run_id)
        now = time.time()
        rows = [
            (run_id, seq + n, p.step, p.series, p.row, p.col, float(p.x), float(p.y), now)
            for n, p in enumerate(p for points in steps for p in points)
        ]
        if not rows:
            return 0
        with self._transaction() as db:
            db.executemany(
                "INSERT INTO points (run_id, seq, step, series, row, col, x, y, t_wall)"
                " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                rows,
            )
        self._seq[run_id] = seq + len(rows)
        return len(rows)

    def mark_resumed(self, run_id: int, chip_url: str, chip_info: dict[str, Any]) -> None:
        with self._transaction() as db:
            db.execute(
                "UPDATE runs SET status = 'running', ended_at = NULL, error = '', host = ?,"
                " pid = ?, chip_info = ? WHERE id = ?",
                (
                    socket.gethostname(),
                    os.getpid(),
                    json.dumps(chip_info, sort_keys=True, default=str),
                    run_id,
                ),
            )
            db.execute(
                "INSERT INTO events (run_id, at, event, detail) VALUES (?, ?, 'resumed', ?)",
                (run_id, _now(), chip_url),
            )
        self._seq.pop(run_id, None)

    def finish(self, run_id: int, status: str, error: str = "") -> None:
        if status not in STATUSES or status == "running":
            raise ValueError(f"a run finishes as completed, aborted or failed, not {status!r}")
        with self._transaction() as db:
            db.execute(
                "UPDATE runs SET status = ?, ended_at = ?, error = ? WHERE id = ?",
                (status, _now(), error, run_id),
            )
            db.execute(
                "INSERT INTO events (run_id, at, event, detail) VALUES (?, ?, ?, ?)",
                (run_id, _now(), status, error),
            )

    def new_group_id(self) -> int:
        row = self._db.execute("SELECT COALESCE(MAX(group_id), 0) + 1 FROM runs").fetchone()
        return int(row[0])

    # ----- reading ------------------------------------------------------------------------
    _RUN_COLUMNS = (
        "r.id, r.procedure, r.params, r.chip_url, r.chip_info, r.instrument,"
        " r.firmware_version, r.calibration, r.software_version, r.total_steps, r.started_at,"
        " r.ended_at, r.status, r.error, r.host, r.pid, r.group_id,"
        " (SELECT COUNT(*) FROM points p WHERE p.run_id = r.id AND NOT p.superseded),"
        " (SELECT COUNT(DISTINCT step) FROM points p WHERE p.run_id = r.id AND NOT p.superseded)"
    )

    def _record(self, row: tuple) -> RunRecord:
        return RunRecord(
            id=row[0],
            procedure=row[1],
            params=json.loads(row[2]),
            chip_url=row[3],
            chip_info=json.loads(row[4]),
            instrument=row[5],
            firmware_version=row[6],
            calibration=row[7],
            software_version=row[8],
            total_steps=row[9],
            started_at=row[10],
            ended_at=row[11],
            status=row[12],
            error=row[13],
            host=row[14],
            pid=row[15],
            group_id=row[16],
            n_points=row[17],
            steps_done=row[18],
        )

    def get_run(self, run_id: int) -> RunRecord:
        row = self._db.execute(
            f"SELECT {self._RUN_COLUMNS} FROM runs r WHERE r.id = ?", (int(run_id),)
        ).fetchone()
        if row is None:
            raise ConfigError(f"no run {run_id} in {self.path}")
        return self._record(row)

    def list_runs(self, procedure: str | None = None) -> list[RunRecord]:
        sql = f"SELECT {self._RUN_COLUMNS} FROM runs r"
        args: tuple = ()
        if procedure:
            sql += " WHERE r.procedure = ?"
            args = (procedure,)
        return [self._record(r) for r in self._db.execute(sql + " ORDER BY r.id", args)]

    def group_runs(self, group_id: int) -> list[RunRecord]:
        rows = self._db.execute(
            f"SELECT {self._RUN_COLUMNS} FROM runs r WHERE r.group_id = ? ORDER BY r.id",
            (group_id,),
        )
        return [self._record(r) for r in rows]

    def points(self, run_id: int) -> PointArrays:
        """The run's valid points (superseded ones are kept in the file but left out here)."""
        rows = self._db.execute(
            "SELECT seq, step, series, row, col, x, y, t_wall FROM points"
            " WHERE run_id = ? AND NOT superseded ORDER BY seq",
            (int(run_id),),
        ).fetchall()
        return PointArrays(rows)

    def last_step(self, run_id: int) -> int:
        """The highest stored step of a run, -1 if none."""
        row = self._db.execute(
            "SELECT COALESCE(MAX(step), -1) FROM points WHERE run_id = ? AND NOT superseded",
            (int(run_id),),
        ).fetchone()
        return int(row[0])

    def steps_stored(self, run_id: int, first: int, last: int) -> int:
        """How many distinct steps in first..last (inclusive) have stored points."""
        row = self._db.execute(
            "SELECT COUNT(DISTINCT step) FROM points WHERE run_id = ? AND NOT superseded"
            " AND step BETWEEN ? AND ?",
            (int(run_id), int(first), int(last)),
        ).fetchone()
        return int(row[0])

    def supersede(self, run_id: int, first: int, last: int) -> int:
        """Mark the points of steps first..last as superseded (re-measured); nothing is deleted."""
        with self._transaction() as db:
            cur = db.execute(
                "UPDATE points SET superseded = 1 WHERE run_id = ? AND NOT superseded"
                " AND step BETWEEN ? AND ?",
                (int(run_id), int(first), int(last)),
            )
        return int(cur.rowcount)

    def events(self, run_id: int) -> list[tuple[str, str, str]]:
        return list(
            self._db.execute(
                "SELECT at, event, detail FROM events WHERE run_id = ? ORDER BY rowid",
                (int(run_id),),
            )
        )

    def integrity_check(self) -> str:
        return str(self._db.execute("PRAGMA integrity_check").fetchone()[0])

    def close(self) -> None:
        self._db.close()

    def __enter__(self) -> RunStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ----- internals ----------------------------------------------------------------------
    def _next_seq(self, run_id: int) -> int:
        if run_id not in self._seq:
            row = self._db.execute(
                "SELECT COALESCE(MAX(seq), -1) + 1 FROM points WHERE run_id = ?", (run_id,)
            ).fetchone()
            self._seq[run_id] = int(row[0])
        return self._seq[run_id]

    @contextlib.contextmanager
    def _transaction(self) -> Iterator[sqlite3.Connection]:
        with deferred_signals():
            self._db.execute("BEGIN IMMEDIATE")
            try:
                yield self._db
            except BaseException:
                self._db.execute("ROLLBACK")
                raise
            self._db.execute("COMMIT")


def iter_runs_arg(store: RunStore, spec: str) -> Iterator[RunRecord]:
    """Expand a runs argument: `5`, `3,4,7`, `2-6`, or `g3` (every run of group 3)."""
    for part in spec.split(","):
        part = part.strip()
        if not part:
            continue
        try:
            if part.lower().startswith("g"):
                runs = store.group_runs(int(part[1:]))
                if not runs:
                    raise ConfigError(f"no runs in group {part[1:]} of {store.path}")
                yield from runs
            elif "-" in part:
                lo, hi = (int(s) for s in part.split("-", 1))
                for rid in range(lo, hi + 1):
                    yield store.get_run(rid)
            else:
                yield store.get_run(int(part))
        except ValueError:
            raise ConfigError(
                f"bad run reference {part!r}: use a run id (5), a list (3,4), a range (2-6) or a group (g3)"
            ) from None
