"""The product is the clone and the wheel: committed data with provenance, nothing read from
beside the checkout, compiled kernels built by the package build, and a wheel that works
installed alone into a fresh environment outside the checkout."""

from __future__ import annotations

import hashlib
import json
import os
import re
import subprocess
import sys
import venv
from pathlib import Path

import pytest
from conftest import FIXTURES, REPO

from neuroflow_hil import __version__, native

CLI = [sys.executable, "-m", "neuroflow_hil.cli"]


def test_every_committed_data_file_is_listed_with_its_sha256():
    listed = dict(re.findall(r"^\| `([^`]+)` \| `([0-9a-f]{64})` \|$",
                             (FIXTURES / "PROVENANCE.md").read_text(), re.MULTILINE))
    present = {p.relative_to(FIXTURES).as_posix(): p for p in FIXTURES.rglob("*")
               if p.is_file() and p.name != "PROVENANCE.md"}
    assert present and set(listed) == set(present)
    for name, path in present.items():
        assert hashlib.sha256(path.read_bytes()).hexdigest() == listed[name], name


def test_nothing_but_the_test_fixture_looks_beside_the_checkout():
    """The optional data's default location is known to the tests in one place (conftest.py),
    so a bare clone, where nothing is beside it, differs from a full one only in the tests
    that skip; the one script that benchmarks that data set looks there as well."""
    tracked = subprocess.run(["git", "ls-files"], cwd=REPO, capture_output=True, text=True,
                             check=True).stdout.split()
    code = [REPO / f for f in tracked
            if f.endswith((".py", ".sh", ".toml", "Makefile")) or f == ".ci/run"]
    pattern = re.compile(r"\.\./shared|[\"']shared[\"']\s*/|/\s*[\"']shared[\"']")
    reaching = sorted(str(p.relative_to(REPO)) for p in code
                      if p.name != "test_packaging.py" and pattern.search(p.read_text()))
    assert reaching == ["scripts/bench_real.py", "tests/conftest.py"]


def _info(env: dict[str, str], cli: list[str] = CLI, cwd: Path | None = None) -> dict:
    res = subprocess.run([*cli, "info", "--chip", "sim://", "--json"], env=env, cwd=cwd,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout)


def test_info_says_which_kernels_run_and_why():
    on = _info(dict(os.environ, NEUROFLOW_HIL_NATIVE="1"))
    assert on["kernels"] == dict.fromkeys(native.KERNELS, "native")
    assert on["software_version"] == __version__
    off = _info(dict(os.environ, NEUROFLOW_HIL_NATIVE="0"))
    assert off["kernels"] == dict.fromkeys(native.KERNELS, "python (NEUROFLOW_HIL_NATIVE=0)")


def test_a_kernel_built_from_other_sources_is_refused(tmp_path):
    """A checkout whose C was edited after the last install runs the Python code, and says so,
    rather than a stale kernel."""
    edited = tmp_path / "native"
    edited.mkdir()
    for part in (*native._HERE.glob("*.c"), *native._HERE.glob("*.h")):
        (edited / part.name).write_bytes(part.read_bytes())
    assert native.sources_digest(edited) == native.sources_digest()
    with (edited / "limits_module.c").open("a") as f:
        f.write("/* edited */\n")
    assert native.sources_digest(edited) != native.sources_digest()
    code = ("from pathlib import Path\n"
            "from neuroflow_hil import native\n"
            f"native._digest_here = lambda: native.sources_digest(Path({str(edited)!r}))\n"
            "print(native.extension('limits_module') is None, native.status('limits_module'))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.startswith("True python (built from other C sources")


def test_version_option_is_the_package_version():
    res = subprocess.run([*CLI, "--version"], capture_output=True, text=True, check=True)
    assert res.stdout.strip() == f"neuroflow-hil, version {__version__}"
    assert f"## {__version__}" in (REPO / "CHANGELOG.md").read_text()


def test_a_wheel_built_without_the_kernels_is_pure_python(tmp_path):
    env = dict(os.environ, NEUROFLOW_HIL_BUILD_NATIVE="0")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "-w",
                    str(tmp_path), str(REPO)], env=env, check=True, capture_output=True,
                   timeout=600)
    wheel, = tmp_path.glob("*.whl")
    assert wheel.name.endswith("-py3-none-any.whl")
    names = subprocess.run([sys.executable, "-m", "zipfile", "-l", str(wheel)],
                           capture_output=True, text=True, check=True).stdout
    assert ".so" not in names and "neuroflow_hil/native/cue_kernel.c" in names


@pytest.mark.slow
def test_the_built_wheel_works_installed_alone_outside_the_checkout(tmp_path):
    dist = tmp_path / "dist"
    subprocess.run(["make", "-C", str(REPO), "dist", f"DIST={dist}"], check=True,
                   capture_output=True, timeout=900)
    wheel, = dist.glob("*.whl")
    assert len(list(dist.glob("*.tar.gz"))) == 1
    names = subprocess.run([sys.executable, "-m", "zipfile", "-l", str(wheel)],
                           capture_output=True, text=True, check=True).stdout
    for kernel in native.KERNELS:
        assert re.search(rf"neuroflow_hil/native/{kernel}\.cpython-.*\.so", names), kernel
    assert "neuroflow_hil/_boards/sim.toml" in names
    assert "neuroflow_hil/_firmware/core/src/" in names and "/build/" not in names
    assert "neuroflow_hil/report/templates/report.html.j2" in names

    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=True)
    bin_dir = env_dir / "bin"
    subprocess.run([str(bin_dir / "python"), "-m", "pip", "install", "--quiet", str(wheel)],
                   check=True, capture_output=True, timeout=900)
    home, work = tmp_path / "home", tmp_path / "work"
    home.mkdir()
    work.mkdir()
    # Nothing of the checkout on the path, a home directory of its own to show nothing is
    # written there, and the run somewhere else entirely.
    env = {"PATH": f"{bin_dir}:/usr/bin:/bin", "HOME": str(home), "MPLBACKEND": "Agg",
           "NEUROFLOW_HIL_FIRMWARE_BUILD": str(tmp_path / "fw-build")}
    cli = [str(bin_dir / "neuroflow-hil")]
    data = _info(env, cli, cwd=work)
    assert data["kernels"] == dict.fromkeys(native.KERNELS, "native")
    assert data["board"] == "sim" and data["rows"] == data["cols"] == 4
    off = _info(dict(env, NEUROFLOW_HIL_NATIVE="0"), cli, cwd=work)
    assert set(off["kernels"].values()) == {"python (NEUROFLOW_HIL_NATIVE=0)"}

    bench = subprocess.run([*cli, "bench", "--source", "synthetic:vehicle", "--frames", "4",
                            "--flow", "dis-ultrafast", "--json"], env=env, cwd=work,
                           capture_output=True, text=True, timeout=600)
    assert bench.returncode == 0, bench.stderr
    result = json.loads(bench.stdout)
    assert result["kernels"] == {"cue_stage": "native", "simulator": "native"}
    assert result["engines"]["dis-ultrafast"]["recall"] >= 0.99
    # the report: its template is package data
    rep = tmp_path / "report"
    rep.mkdir()
    (rep / "bench.json").write_text(bench.stdout)
    for args in (["characterize", "variation", "--db", "runs.db", "--no-progress"],
                 ["report", "--db", "runs.db", "--bench", "bench.json", "-o", "r.html", "--no-progress"]):
        done = subprocess.run([*cli, *args], env=env, cwd=rep, capture_output=True, text=True, timeout=600)
        assert done.returncode == 0, done.stdout + done.stderr
    page = (rep / "r.html").read_text()
    assert page.count('data-kind="fig2"') == 1 and page.count("<img ") == 3
    # the B1500 bench: its pyvisa-sim grammar file is package data
    visa = subprocess.run([*cli, "info", "--chip", "visa://GPIB0::17::INSTR@sim", "--json"],
                          env=env, cwd=work, capture_output=True, text=True, timeout=300)
    assert visa.returncode == 0, visa.stderr
    assert json.loads(visa.stdout)["backend"] == "visa"
    # the firmware sources are in the wheel: the host port builds from them
    fw = subprocess.run([*cli, "firmware", "build", "--port", "host"], env=env, cwd=work,
                        capture_output=True, text=True, timeout=600)
    assert fw.returncode == 0, fw.stdout + fw.stderr
    assert (tmp_path / "fw-build" / "host" / "nf_host").is_file()
    assert not any(home.rglob("neuroflow-hil*")), sorted(home.rglob("*"))
    assert not any(work.iterdir())
