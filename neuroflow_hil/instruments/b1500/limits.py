"""What each B1500A module can physically do, checked before any command is sent.

Values from the module data sheets: medium/high-resolution SMUs force up to 100 V with up to
100 mA compliance, the high-power SMU 200 V / 1 A; the SPGU's pulse outputs reach +-40 V.
Pulsed SMU sources need pulses of 0.5 ms..2 s.
"""

from __future__ import annotations

from dataclasses import dataclass

from neuroflow_hil.driver.errors import LimitError


@dataclass(frozen=True)
class ModuleLimits:
    model: str
    kind: str  # "SMU" or "SPGU"
    v_max: float
    i_max: float = 0.0
    pulse_width_min_s: float = 5e-4
    pulse_width_max_s: float = 2.0


MODULES: dict[str, ModuleLimits] = {
    "B1517A": ModuleLimits("B1517A", "SMU", 100.0, 0.1),  # HRSMU
    "B1511B": ModuleLimits("B1511B", "SMU", 100.0, 0.1),  # MPSMU
    "B1511A": ModuleLimits("B1511A", "SMU", 100.0, 0.1),
    "B1510A": ModuleLimits("B1510A", "SMU", 200.0, 1.0),  # HPSMU
    "B1525A": ModuleLimits("B1525A", "SPGU", 40.0, 0.0, 1e-8, 10.0),
}


def module_limits(model: str) -> ModuleLimits:
    try:
        return MODULES[model]
    except KeyError:
        raise LimitError(
            f"B1500 module {model!r} is not supported here; known: {', '.join(sorted(MODULES))}"
        ) from None


def check_force(lim: ModuleLimits, volts: float, compliance_a: float | None, what: str) -> None:
    if abs(volts) > lim.v_max:
        raise LimitError(
            f"{what}: {volts:g} V is beyond the {lim.model} {lim.kind} range of +-{lim.v_max:g} V"
        )
    if compliance_a is not None and not 0 < abs(compliance_a) <= lim.i_max:
        raise LimitError(
            f"{what}: compliance {compliance_a:g} A is outside the {lim.model} range "
            f"0..{lim.i_max:g} A"
        )


def check_pulse_width(lim: ModuleLimits, width_s: float, what: str) -> None:
    if not lim.pulse_width_min_s <= width_s <= lim.pulse_width_max_s:
        raise LimitError(
            f"{what}: pulse width {width_s:g} s is outside the {lim.model} range "
            f"{lim.pulse_width_min_s:g}..{lim.pulse_width_max_s:g} s"
        )
