"""The B1500A ASCII data output (`FMT 1`, `2`, `21`, `22`): parse it and, for the simulated
instrument, write it.

One data item is a header plus a number, items are comma separated:

* `FMT 1`  — `SCT+DDD.DDDE+XX`: status letter, channel letter, data type, 12-digit number.
* `FMT 2`  — the 12-digit number alone.
* `FMT 21` — `SSSCT+D.DDDDDDE+XX`: 3-digit status bit field, channel, type, 13-digit number.
* `FMT 22` — the 13-digit number alone.

Status letters (FMT 1): N normal, C this channel at compliance, T another channel at compliance,
V over range, X oscillation, W/E first-or-intermediate/last sweep source step. The FMT 21
status is a bit sum: 1 A/D overflow, 2 oscillation, 4 another channel at compliance, 8 this
channel at compliance, 128 end of data. Channel letters A..J are SMU slots 1..10.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from neuroflow_hil.driver.errors import ChipError

CHANNEL_LETTERS = "ABCDEFGHIJ"
#: Value the instrument writes when the data has no meaning (over range, aborted sweep).
DUMMY_VALUE = 199.999e99

_LETTER_TO_BITS = {"N": 0, "C": 8, "T": 4, "V": 1, "X": 2, "W": 0, "E": 0}
_BITS_TO_LETTER = ((8, "C"), (4, "T"), (1, "V"), (2, "X"))

_ITEM_12 = re.compile(r"^(?P<st>[A-Z])(?P<ch>[A-Za-z])(?P<ty>[A-Za-z])(?P<val>[+-][0-9.E+-]+)$")
_ITEM_13 = re.compile(r"^(?P<st>\d{3})(?P<ch>[A-Za-z])(?P<ty>[A-Za-z])(?P<val>[+-][0-9.E+-]+)$")


class DataFormatError(ChipError):
    """The instrument returned data that does not fit the selected FMT."""


@dataclass(frozen=True)
class Reading:
    """One data item: value in SI units, status bits, channel (0 = none/time), data type."""

    value: float
    status: int = 0
    channel: int = 0
    kind: str = ""

    @property
    def compliance(self) -> bool:
        """This channel reached its compliance: the value is the compliance limit."""
        return bool(self.status & 8)

    @property
    def valid(self) -> bool:
        return not self.status & (1 | 2 | 64)


def status_letter(bits: int) -> str:
    for bit, letter in _BITS_TO_LETTER:
        if bits & bit:
            return letter
    return "N"


def _channel_number(letter: str) -> int:
    idx = CHANNEL_LETTERS.find(letter.upper())
    return idx + 1 if idx >= 0 else 0


def _number(text: str, item: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise DataFormatError(f"not a number in B1500 data item {item!r}") from None


def parse(raw: str, fmt: int) -> list[Reading]:
    """Split one response line into readings according to the `FMT` format in use."""
    items = [s.strip() for s in raw.strip().split(",") if s.strip()]
    out: list[Reading] = []
    for item in items:
        if fmt in (2, 22):
            out.append(Reading(_number(item, item)))
            continue
        pattern = _ITEM_12 if fmt == 1 else _ITEM_13 if fmt == 21 else None
        if pattern is None:
            raise DataFormatError(f"FMT {fmt} is not supported (use 1, 2, 21 or 22)")
        m = pattern.match(item)
        if m is None:
            raise DataFormatError(f"B1500 data item {item!r} does not match FMT {fmt}")
        st = m["st"]
        bits = int(st) if fmt == 21 else _LETTER_TO_BITS.get(st, 0)
        out.append(Reading(_number(m["val"], item), bits, _channel_number(m["ch"]), m["ty"]))
    return out


def _eng12(value: float) -> str:
    """12 characters: sign, 3.3 digit mantissa, engineering exponent (e.g. +123.456E-09)."""
    if value == 0:
        return "+000.000E+00"
    exp = 0
    mag = abs(value)
    while mag >= 999.9995 and exp < 99:
        mag /= 1000.0
        exp += 3
    while mag < 0.9995 and exp > -99:
        mag *= 1000.0
        exp -= 3
    sign = "-" if value < 0 else "+"
    return f"{sign}{mag:07.3f}E{exp:+03d}"


def _sci13(value: float) -> str:
    """13 characters: +D.DDDDDDE+XX."""
    return f"{value:+.6E}"


def format_item(reading: Reading, fmt: int) -> str:
    """Write one data item as the instrument does (used by the simulated B1500A)."""
    ch = CHANNEL_LETTERS[reading.channel - 1] if 1 <= reading.channel <= 10 else "Z"
    if fmt == 1:
        return f"{status_letter(reading.status)}{ch}{reading.kind}{_eng12(reading.value)}"
    if fmt == 2:
        return _eng12(reading.value)
    if fmt == 21:
        return f"{reading.status:03d}{ch}{reading.kind}{_sci13(reading.value)}"
    if fmt == 22:
        return _sci13(reading.value)
    raise DataFormatError(f"FMT {fmt} is not supported (use 1, 2, 21 or 22)")


def format_items(readings: list[Reading], fmt: int) -> str:
    return ",".join(format_item(r, fmt) for r in readings)
