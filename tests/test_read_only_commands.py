"""Read-only commands never create a run database, and the hints `characterize` prints work
as printed (they carry the `--db` of the run)."""

from __future__ import annotations

import shlex
from pathlib import Path

import pytest
from click.testing import CliRunner

from neuroflow_hil.characterization.store import RunStore
from neuroflow_hil.cli import cli
from neuroflow_hil.driver.errors import ConfigError

READ_ONLY = [
    ["runs", "list"],
    ["runs", "show", "1"],
    ["runs", "plot", "1", "-o", "{tmp}/x.png"],
    ["runs", "export", "1", "-o", "{tmp}/x.csv"],
    ["calibrate", "--runs", "1", "-o", "{tmp}/c.toml"],
    ["characterize", "transfer", "--resume", "1"],
]


@pytest.mark.parametrize("args", READ_ONLY, ids=lambda a: " ".join(a[:2]))
def test_a_missing_database_is_an_error_naming_it_and_no_file_is_left(
    tmp_path: Path, args: list[str]
) -> None:
    db = tmp_path / "nope.db"
    argv = [a.format(tmp=tmp_path) for a in args] + ["--db", str(db)]
    res = CliRunner().invoke(cli, argv)
    assert res.exit_code != 0
    assert f"run database not found: {db}" in res.output
    assert "Traceback" not in res.output
    assert list(tmp_path.iterdir()) == []


def test_a_file_that_is_not_a_run_database_is_refused_unchanged(tmp_path: Path) -> None:
    other = tmp_path / "other.db"
    other.write_bytes(b"")  # an empty file is a valid, empty SQLite database
    with pytest.raises(ConfigError, match="not a run database"):
        RunStore(other, must_exist=True)
    assert other.read_bytes() == b""


def test_following_the_printed_hints_reads_the_same_database(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    db = tmp_path / "my runs.db"  # a space: the hint must quote it
    res = CliRunner().invoke(
        cli,
        ["characterize", "switching", "--chip", "sim://", "--db", str(db), "--no-progress"],
    )
    assert res.exit_code == 0, res.output
    hints = {
        line.split(":", 1)[0]: line.split(":", 1)[1].strip()
        for line in res.output.splitlines()
        if line.startswith(("plot:", "report:"))
    }
    assert set(hints) == {"plot", "report"}
    plot = shlex.split(hints["plot"])
    assert plot[:3] == ["neuroflow-hil", "runs", "plot"] and str(db) in plot
    out = CliRunner().invoke(cli, plot[1:])
    assert out.exit_code == 0, out.output
    assert (tmp_path / "switching.png").stat().st_size > 1000
    assert sorted(p.name for p in tmp_path.iterdir() if p.suffix == ".db") == ["my runs.db"]
    assert str(db) in shlex.split(hints["report"])
