"""Fault injection between host and firmware: a pyserial-like port that wraps another and
corrupts, drops, duplicates and delays bytes at set rates, reproducibly from a seed.

Faults apply in both directions (what the host writes and what it reads back), so the firmware
sees broken requests and the host sees broken replies. Counters record what was injected.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class FaultRates:
    """Per-byte probabilities (corrupt, drop, duplicate) and per-write delay probability."""

    corrupt: float = 0.0
    drop: float = 0.0
    duplicate: float = 0.0
    delay: float = 0.0
    delay_s: float = 0.005

    def __post_init__(self) -> None:
        for name in ("corrupt", "drop", "duplicate", "delay"):
            p = getattr(self, name)
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"fault rate '{name}' must be within 0..1, got {p!r}")
        if self.delay_s < 0:
            raise ValueError(f"delay_s must be non-negative, got {self.delay_s!r}")


@dataclass
class FaultCounts:
    corrupted: int = 0
    dropped: int = 0
    duplicated: int = 0
    delayed: int = 0
    bytes_seen: int = 0
    by_direction: dict[str, int] = field(default_factory=lambda: {"tx": 0, "rx": 0})


class _FaultInjector:
    """The seeded mangling both wrappers share; `enabled = False` passes bytes untouched."""

    def __init__(self, rates: FaultRates, seed: int = 0, directions: str = "both") -> None:
        if directions not in ("both", "tx", "rx"):
            raise ValueError("directions must be 'both', 'tx' or 'rx'")
        self.rates = rates
        self.counts = FaultCounts()
        self.enabled = True
        self._rng = np.random.default_rng(seed)
        self._tx = directions in ("both", "tx")
        self._rx = directions in ("both", "rx")

    # ----- the mangling -------------------------------------------------------------------
    def _mangle(self, data: bytes, direction: str) -> bytes:
        r = self.rates
        n = len(data)
        if not n or not self.enabled:
            return data
        rng = self._rng
        self.counts.bytes_seen += n
        arr = np.frombuffer(data, dtype=np.uint8).copy()
        hit = rng.random(n) < r.corrupt
        k = int(hit.sum())
        if k:
            # XOR with a non-zero value: the byte is guaranteed to change.
            arr[hit] ^= rng.integers(1, 256, size=k, dtype=np.uint8)
            self.counts.corrupted += k
        nd = nu = 0
        if r.drop or r.duplicate:
            repeat = np.ones(n, dtype=np.int64)
            drop = rng.random(n) < r.drop
            dup = rng.random(n) < r.duplicate
            repeat[dup] = 2
            repeat[drop] = 0
            nd, nu = int(drop.sum()), int((dup & ~drop).sum())
            if nd or nu:
                arr = np.repeat(arr, repeat)
        self.counts.dropped += nd
        self.counts.duplicated += nu
        self.counts.by_direction[direction] += k + nd + nu
        return arr.tobytes()

    def _maybe_delay(self) -> None:
        if self.enabled and self.rates.delay and self._rng.random() < self.rates.delay:
            self.counts.delayed += 1
            time.sleep(self.rates.delay_s)



class FaultyPort(_FaultInjector):
    """Wraps a pyserial-like port (`read`, `write`, `in_waiting`, `timeout`, ...)."""

    def __init__(self, port: Any, rates: FaultRates, seed: int = 0, directions: str = "both"):
        super().__init__(rates, seed, directions)
        self.port = port
        self._pending = bytearray()  # read-side bytes already mangled, not yet returned

    @property
    def timeout(self) -> float | None:
        return self.port.timeout

    @timeout.setter
    def timeout(self, value: float | None) -> None:
        self.port.timeout = value

    @property
    def in_waiting(self) -> int:
        return len(self._pending) + self.port.in_waiting

    def write(self, data: bytes) -> int | None:
        self._maybe_delay()
        out = self._mangle(bytes(data), "tx") if self._tx else bytes(data)
        self.port.write(out)
        return len(data)

    def read(self, size: int = 1) -> bytes:
        if len(self._pending) < size:
            # Block (up to the port's timeout) only when there is nothing to hand back yet.
            raw = b"" if self._pending else self.port.read(1)
            waiting = self.port.in_waiting
            if waiting:
                raw += self.port.read(waiting)
            if raw:
                self._maybe_delay()
                self._pending += self._mangle(raw, "rx") if self._rx else raw
        out = bytes(self._pending[:size])
        del self._pending[:size]
        return out

    def reset_input_buffer(self) -> None:
        self._pending.clear()
        self.port.reset_input_buffer()

    def flush(self) -> None:
        self.port.flush()

    def close(self) -> None:
        self.port.close()

    @property
    def is_open(self) -> bool:
        return bool(self.port.is_open)

    def __enter__(self) -> FaultyPort:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class FaultyLink(_FaultInjector):
    """Wraps a `ByteLink` (the driver's own transport interface) the same way: cheaper per
    byte than going through a pyserial-like port, for long fault runs."""

    def __init__(self, link: Any, rates: FaultRates, seed: int = 0, directions: str = "both"):
        super().__init__(rates, seed, directions)
        self.link = link
        self.name = f"{link.name} (faulty)"

    def write(self, data: bytes) -> None:
        self._maybe_delay()
        self.link.write(self._mangle(bytes(data), "tx") if self._tx else data)

    def read_some(self, timeout_s: float, want: int = 1) -> bytes:
        raw = self.link.read_some(timeout_s, want)
        if not raw or not self._rx:
            return raw
        self._maybe_delay()
        return self._mangle(raw, "rx")

    def discard_input(self) -> None:
        self.link.discard_input()

    def close(self) -> None:
        self.link.close()


def parse_faults(spec: str) -> tuple[FaultRates, int]:
    """`"corrupt=0.01,drop=0.001,seed=3"` (a chip URL's `faults=` option) -> rates and seed."""
    fields: dict[str, float] = {}
    seed = 0
    for item in filter(None, (p.strip() for p in spec.split(","))):
        key, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"fault setting {item!r} must be NAME=VALUE")
        if key == "seed":
            seed = int(value)
        elif key in ("corrupt", "drop", "duplicate", "delay", "delay_s"):
            fields[key] = float(value)
        else:
            raise ValueError(
                f"unknown fault setting {key!r}; use corrupt, drop, duplicate, delay, delay_s, seed"
            )
    return FaultRates(**fields), seed
