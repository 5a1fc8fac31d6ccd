"""Generate the firmware's board header (`board.h`) from a board file.

The firmware never states a limit, channel or gain of its own: everything it enforces comes
from this header, and the host reads the same TOML, so both refuse the same requests. Values
are emitted in the integer units the firmware computes in (mV, ns, pA, ppm) next to the
floating-point SI value, so no core needs floating point to check a limit.

    python -m neuroflow_hil.firmware.boardgen BOARD OUT.h
"""

from __future__ import annotations

import sys
from pathlib import Path

from neuroflow_hil.driver.boards import Board, load_board
from neuroflow_hil.driver.errors import ConfigError


def _c_float(x: float) -> str:
    # parenthesised so `-NF_X` or `a-NF_X` never turns into a decrement
    return f"({float(x)!r})" if x < 0 else repr(float(x))


def _int_define(name: str, value: int, suffix: str = "") -> str:
    return f"#define {name} ({value}{suffix})" if value < 0 else f"#define {name} {value}{suffix}"


def render_header(board: Board) -> str:
    """The C header text for `board` (deterministic: same board file, same bytes)."""
    hw = board.hardware
    if hw is None:
        raise ConfigError(
            f"board {board.name!r} has no hardware tables ([mcu], [channels], [dac], ...); "
            "a firmware header needs them"
        )
    lim = board.limits
    src = board.path.name if board.path else board.name
    out = [
        f"/* Generated from boards/{src} by neuroflow_hil.firmware.boardgen. Do not edit. */",
        "#ifndef NF_BOARD_H",
        "#define NF_BOARD_H",
        "",
        "#include <stdint.h>",
        "",
        f'#define NF_BOARD_NAME "{board.name}"',
        f'#define NF_BOARD_MCU "{hw.mcu.part}"',
        _int_define("NF_BOARD_ROWS", board.rows),
        _int_define("NF_BOARD_COLS", board.cols),
        _int_define("NF_BOARD_CHANNELS", hw.channel_count),
        _int_define("NF_BOARD_CLOCK_HZ", hw.mcu.clock_hz, "u"),
        _int_define("NF_BOARD_UART_BAUD", hw.baud, "u"),
        _int_define("NF_BOARD_USB_VID", hw.usb_vid, "u"),
        _int_define("NF_BOARD_USB_PID", hw.usb_pid, "u"),
        "",
        "/* Safety limits (board file [limits]) */",
        f"#define NF_LIMIT_VGS_MAX_ABS_V {_c_float(lim.vgs_max_abs_v)}",
        _int_define("NF_LIMIT_VGS_MAX_ABS_MV", round(lim.vgs_max_abs_v * 1e3)),
        f"#define NF_LIMIT_READ_VGS_MAX_ABS_V {_c_float(lim.read_vgs_max_abs_v)}",
        _int_define("NF_LIMIT_READ_VGS_MAX_ABS_MV", round(lim.read_vgs_max_abs_v * 1e3)),
        f"#define NF_LIMIT_PULSE_WIDTH_MIN_S {_c_float(lim.pulse_width_min_s)}",
        _int_define("NF_LIMIT_PULSE_WIDTH_MIN_NS", round(lim.pulse_width_min_s * 1e9), "ull"),
        f"#define NF_LIMIT_PULSE_WIDTH_MAX_S {_c_float(lim.pulse_width_max_s)}",
        _int_define("NF_LIMIT_PULSE_WIDTH_MAX_NS", round(lim.pulse_width_max_s * 1e9), "ull"),
        f"#define NF_LIMIT_VDS_MIN_V {_c_float(lim.vds_min_v)}",
        _int_define("NF_LIMIT_VDS_MIN_MV", round(lim.vds_min_v * 1e3)),
        f"#define NF_LIMIT_VDS_MAX_V {_c_float(lim.vds_max_v)}",
        _int_define("NF_LIMIT_VDS_MAX_MV", round(lim.vds_max_v * 1e3)),
        f"#define NF_LIMIT_COMPLIANCE_A {_c_float(lim.compliance_a)}",
        _int_define("NF_LIMIT_COMPLIANCE_PA", round(lim.compliance_a * 1e12), "ull"),
        f"#define NF_LIMIT_DUTY_CYCLE_MAX {_c_float(lim.duty_cycle_max)}",
        _int_define("NF_LIMIT_DUTY_CYCLE_MAX_PPM", round(lim.duty_cycle_max * 1e6), "u"),
        f"#define NF_LIMIT_WATCHDOG_TIMEOUT_S {_c_float(lim.watchdog_timeout_s)}",
        _int_define("NF_LIMIT_WATCHDOG_TIMEOUT_MS", round(lim.watchdog_timeout_s * 1e3), "u"),
        _int_define("NF_HEARTBEAT_MS", round(hw.heartbeat_s * 1e3), "u"),
        "",
        "/* Gate DAC ([dac]) and drain bias DAC ([bias_dac]) */",
        _int_define("NF_DAC_BITS", hw.gate_dac.bits),
        f"#define NF_DAC_SPAN_MIN_V {_c_float(hw.gate_dac.span_min_v)}",
        f"#define NF_DAC_SPAN_MAX_V {_c_float(hw.gate_dac.span_max_v)}",
        _int_define("NF_DAC_SPAN_MIN_MV", round(hw.gate_dac.span_min_v * 1e3)),
        _int_define("NF_DAC_SPAN_MAX_MV", round(hw.gate_dac.span_max_v * 1e3)),
        _int_define("NF_DAC_SPAN_CODE", hw.gate_dac.span_code),
        _int_define("NF_BIAS_DAC_CHANNEL", hw.bias_dac.channel),
        _int_define("NF_BIAS_DAC_SPAN_MIN_MV", round(hw.bias_dac.span_min_v * 1e3)),
        _int_define("NF_BIAS_DAC_SPAN_MAX_MV", round(hw.bias_dac.span_max_v * 1e3)),
        _int_define("NF_BIAS_DAC_SPAN_CODE", hw.bias_dac.span_code),
        _int_define("NF_SWITCH_DEVICES", hw.switch_devices),
        "",
        "/* ADC ([adc]) */",
        _int_define("NF_ADC_DEVICES", hw.adc.devices),
        _int_define("NF_ADC_CHANNELS_PER_DEVICE", hw.adc.channels_per_device),
        _int_define("NF_ADC_BITS", hw.adc.bits),
        f"#define NF_ADC_RANGE_V {_c_float(hw.adc.range_v)}",
        _int_define("NF_ADC_RANGE_MV", round(hw.adc.range_v * 1e3)),
        "",
        "/* TIA gains ([tia]), lowest first: I = V_adc / gain */",
        _int_define("NF_TIA_GAIN_COUNT", len(hw.tia.gains_v_per_a)),
        f"#define NF_TIA_OUTPUT_MAX_V {_c_float(hw.tia.output_max_v)}",
        "#define NF_TIA_GAINS_V_PER_A { "
        + ", ".join(_c_float(g) for g in hw.tia.gains_v_per_a) + " }",
        "#define NF_TIA_SETTLE_NS { "
        + ", ".join(f"{round(s * 1e9)}u" for s in hw.tia.settle_s) + " }",
        "",
        "/* Cell -> channel map ([channels].map), row-major: channel of cell (r, c) is",
        "   NF_CHANNEL_OF_CELL[r * NF_BOARD_COLS + c] */",
        "#define NF_CHANNEL_OF_CELL { "
        + ", ".join(str(ch) for row in hw.channel_map for ch in row) + " }",
        "",
        "#endif /* NF_BOARD_H */",
        "",
    ]
    return "\n".join(out)


def write_header(board_name_or_path: str | Path, out: str | Path) -> Path:
    """Write the header for a board; leaves the file untouched when the text is unchanged,
    so `make` does not rebuild the firmware for nothing."""
    text = render_header(load_board(board_name_or_path))
    out = Path(out)
    if out.is_file() and out.read_text() == text:
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(out.suffix + ".tmp")
    tmp.write_text(text)
    tmp.replace(out)
    return out


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2:
        print("usage: python -m neuroflow_hil.firmware.boardgen BOARD OUT.h", file=sys.stderr)
        return 2
    try:
        write_header(args[0], args[1])
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
