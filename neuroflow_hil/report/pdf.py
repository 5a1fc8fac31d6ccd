"""The report as a PDF: the HTML page printed by headless Chromium, where it is installed."""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from pathlib import Path

from neuroflow_hil.driver.errors import ConfigError
from neuroflow_hil.outputs import write_atomically

BROWSER_ENV = "NEUROFLOW_HIL_CHROMIUM"
CANDIDATES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")


def find_browser() -> str | None:
    """`$NEUROFLOW_HIL_CHROMIUM`, else the first Chromium on PATH."""
    env = os.environ.get(BROWSER_ENV)
    if env:
        return shutil.which(env) or (env if Path(env).is_file() else None)
    return next((p for p in map(shutil.which, CANDIDATES) if p), None)


def print_pdf(html: Path, out: Path, timeout_s: float = 180.0) -> Path:
    """Print `html` to `out` (A4, no header or footer); a clear error when it cannot."""
    browser = find_browser()
    if browser is None:
        raise ConfigError(
            "--pdf needs Chromium to print the page, and none was found "
            f"(install it, e.g. `apt-get install chromium`, or name it in {BROWSER_ENV}); "
            "the HTML report was written"
        )
    with tempfile.TemporaryDirectory(prefix="neuroflow-report-") as profile:
        tmp = Path(profile) / "report.pdf"
        cmd = [
            browser,
            "--headless",
            # Running as root (CI, containers) needs it; the page is our own file, no network.
            "--no-sandbox",
            "--disable-gpu",
            "--no-pdf-header-footer",
            f"--user-data-dir={profile}",
            f"--print-to-pdf={tmp}",
            html.resolve().as_uri(),
        ]
        try:
            done = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
        except subprocess.TimeoutExpired:
            raise ConfigError(f"Chromium did not print the report within {timeout_s:.0f} s") from None
        if not tmp.is_file() or tmp.read_bytes()[:5] != b"%PDF-":
            tail = (done.stderr or done.stdout).strip().splitlines()[-3:]
            why = " / ".join(tail)
            raise ConfigError(f"Chromium did not print the report (exit {done.returncode}): {why}")
        write_atomically(out, tmp.read_bytes())
    return out
