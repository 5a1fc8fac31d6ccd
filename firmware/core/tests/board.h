/* Fixed board for the core unit tests and fuzzing: the limits of boards/sim.toml (which
   vectors/errors.json assumes) on the qemu-mps2 hardware tables, 4x4. Kept constant so the
   tests do not move when a board file is retuned. Same macros as the generated board.h.
   Built with -DNF_TEST_BOARD_16X16 it is a 16x16 variant (256 cells and channels, one ADC
   per 8 channels, reversed channel map, same limits): the board-independent core tests and
   the fuzzer also run on it (make -C firmware test-16x16, fuzz-16x16), so nothing in the
   core assumes 4x4. */
#ifndef NF_BOARD_H
#define NF_BOARD_H

#include <stdint.h>

#define NF_BOARD_NAME "sim"
#define NF_BOARD_MCU "CMSDK-CM3"
#ifdef NF_TEST_BOARD_16X16
#define NF_BOARD_ROWS 16
#define NF_BOARD_COLS 16
#define NF_BOARD_CHANNELS 256
#else
#define NF_BOARD_ROWS 4
#define NF_BOARD_COLS 4
#define NF_BOARD_CHANNELS 16
#endif
#define NF_BOARD_CLOCK_HZ 25000000u
#define NF_BOARD_UART_BAUD 921600u
#define NF_BOARD_USB_VID 4617u
#define NF_BOARD_USB_PID 20039u

/* Safety limits (board file [limits]) */
#define NF_LIMIT_VGS_MAX_ABS_V 15.0
#define NF_LIMIT_VGS_MAX_ABS_MV 15000
#define NF_LIMIT_READ_VGS_MAX_ABS_V 10.0
#define NF_LIMIT_READ_VGS_MAX_ABS_MV 10000
#define NF_LIMIT_PULSE_WIDTH_MIN_S 1e-06
#define NF_LIMIT_PULSE_WIDTH_MIN_NS 1000ull
#define NF_LIMIT_PULSE_WIDTH_MAX_S 1.0
#define NF_LIMIT_PULSE_WIDTH_MAX_NS 1000000000ull
#define NF_LIMIT_VDS_MIN_V 0.0
#define NF_LIMIT_VDS_MIN_MV 0
#define NF_LIMIT_VDS_MAX_V 2.0
#define NF_LIMIT_VDS_MAX_MV 2000
#define NF_LIMIT_COMPLIANCE_A 0.001
#define NF_LIMIT_COMPLIANCE_PA 1000000000ull
#define NF_LIMIT_DUTY_CYCLE_MAX 1.0
/* a test program may build the core with a lower duty cycle (test_duty: 50 %) */
#ifndef NF_TEST_DUTY_PPM
#define NF_TEST_DUTY_PPM 1000000u
#endif
#define NF_LIMIT_DUTY_CYCLE_MAX_PPM NF_TEST_DUTY_PPM
#define NF_LIMIT_WATCHDOG_TIMEOUT_S 0.5
#define NF_LIMIT_WATCHDOG_TIMEOUT_MS 500u
#define NF_HEARTBEAT_MS 100u

/* Gate DAC ([dac]) and drain bias DAC ([bias_dac]) */
#define NF_DAC_BITS 16
#define NF_DAC_SPAN_MIN_V (-15.0)
#define NF_DAC_SPAN_MAX_V 15.0
#define NF_DAC_SPAN_MIN_MV (-15000)
#define NF_DAC_SPAN_MAX_MV 15000
#define NF_DAC_SPAN_CODE 4
#define NF_BIAS_DAC_CHANNEL 0
#define NF_BIAS_DAC_SPAN_MIN_MV (-10000)
#define NF_BIAS_DAC_SPAN_MAX_MV 10000
#define NF_BIAS_DAC_SPAN_CODE 3
#define NF_SWITCH_DEVICES 2

/* ADC ([adc]) */
#ifdef NF_TEST_BOARD_16X16
#define NF_ADC_DEVICES 32
#else
#define NF_ADC_DEVICES 2
#endif
#define NF_ADC_CHANNELS_PER_DEVICE 8
#define NF_ADC_BITS 16
#define NF_ADC_RANGE_V 10.0
#define NF_ADC_RANGE_MV 10000

/* TIA gains ([tia]), lowest first: I = V_adc / gain */
#define NF_TIA_GAIN_COUNT 4
#define NF_TIA_OUTPUT_MAX_V 10.0
#define NF_TIA_GAINS_V_PER_A { 10000.0, 1000000.0, 100000000.0, 10000000000.0 }
#define NF_TIA_SETTLE_NS { 1000u, 5000u, 100000u, 2000000u }

/* Cell -> channel map ([channels].map), row-major: channel of cell (r, c) is
   NF_CHANNEL_OF_CELL[r * NF_BOARD_COLS + c] */
#ifdef NF_TEST_BOARD_16X16
#define NF_CHANNEL_OF_CELL { \
    255, 254, 253, 252, 251, 250, 249, 248, 247, 246, 245, 244, 243, 242, 241, 240, \
    239, 238, 237, 236, 235, 234, 233, 232, 231, 230, 229, 228, 227, 226, 225, 224, \
    223, 222, 221, 220, 219, 218, 217, 216, 215, 214, 213, 212, 211, 210, 209, 208, \
    207, 206, 205, 204, 203, 202, 201, 200, 199, 198, 197, 196, 195, 194, 193, 192, \
    191, 190, 189, 188, 187, 186, 185, 184, 183, 182, 181, 180, 179, 178, 177, 176, \
    175, 174, 173, 172, 171, 170, 169, 168, 167, 166, 165, 164, 163, 162, 161, 160, \
    159, 158, 157, 156, 155, 154, 153, 152, 151, 150, 149, 148, 147, 146, 145, 144, \
    143, 142, 141, 140, 139, 138, 137, 136, 135, 134, 133, 132, 131, 130, 129, 128, \
    127, 126, 125, 124, 123, 122, 121, 120, 119, 118, 117, 116, 115, 114, 113, 112, \
    111, 110, 109, 108, 107, 106, 105, 104, 103, 102, 101, 100, 99, 98, 97, 96, \
    95, 94, 93, 92, 91, 90, 89, 88, 87, 86, 85, 84, 83, 82, 81, 80, \
    79, 78, 77, 76, 75, 74, 73, 72, 71, 70, 69, 68, 67, 66, 65, 64, \
    63, 62, 61, 60, 59, 58, 57, 56, 55, 54, 53, 52, 51, 50, 49, 48, \
    47, 46, 45, 44, 43, 42, 41, 40, 39, 38, 37, 36, 35, 34, 33, 32, \
    31, 30, 29, 28, 27, 26, 25, 24, 23, 22, 21, 20, 19, 18, 17, 16, \
    15, 14, 13, 12, 11, 10, 9, 8, 7, 6, 5, 4, 3, 2, 1, 0 \
}
#else
#define NF_CHANNEL_OF_CELL { 0, 1, 2, 3, 7, 6, 5, 4, 8, 9, 10, 11, 15, 14, 13, 12 }
#endif

#endif /* NF_BOARD_H */
