/* Fixed board for the core unit tests and fuzzing: the limits of boards/sim.toml (which
   vectors/errors.json assumes) on the qemu-mps2 hardware tables, 4x4. Kept constant so the
   tests do not move when a board file is retuned. Same macros as the generated board.h. */
#ifndef NF_BOARD_H
#define NF_BOARD_H

#include <stdint.h>

#define NF_BOARD_NAME "sim"
#define NF_BOARD_MCU "CMSDK-CM3"
#define NF_BOARD_ROWS 4
#define NF_BOARD_COLS 4
#define NF_BOARD_CHANNELS 16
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
#define NF_ADC_DEVICES 2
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
#define NF_CHANNEL_OF_CELL { 0, 1, 2, 3, 7, 6, 5, 4, 8, 9, 10, 11, 15, 14, 13, 12 }

#endif /* NF_BOARD_H */
