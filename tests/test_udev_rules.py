"""The udev rule file names the USB ids the real board's file declares."""

from __future__ import annotations

import re
from pathlib import Path

from neuroflow_hil.driver.boards import load_board

REPO = Path(__file__).resolve().parent.parent


def test_udev_rules_match_the_board_file():
    usb = load_board("neuroflow-r1").raw["usb"]
    text = (REPO / "udev" / "99-neuroflow.rules").read_text()
    rules = [ln for ln in text.replace("\\\n", " ").splitlines() if ln and not ln.startswith("#")]
    assert len(rules) == 3
    for rule in rules:
        vids = re.findall(r'ATTRS?\{idVendor\}=="([0-9a-f]{4})"', rule)
        pids = re.findall(r'ATTRS?\{idProduct\}=="([0-9a-f]{4})"', rule)
        assert vids == [f"{usb['vid']:04x}"] and pids == [f"{usb['pid']:04x}"], rule
    assert any('SUBSYSTEM=="usb"' in r and "uaccess" in r for r in rules)
    assert any('SUBSYSTEM=="tty"' in r and "SYMLINK" in r for r in rules)
