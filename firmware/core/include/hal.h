/* The hardware layer the portable core runs on. Every port (host, qemu-mps2, the real board)
 * implements these functions; the core calls nothing else outside <string.h>.
 *
 * Units: time in nanoseconds, voltages in millivolts, channels are the board's DAC/ADC channel
 * numbers (the core maps cells to channels with NF_CHANNEL_OF_CELL from board.h).
 *
 * Context: the core is not re-entrant. A port calls nf_core_rx(), nf_core_poll() and
 * nf_core_timer_expired() from one context (its main loop); an interrupt handler that receives
 * UART bytes or sees the timer fire only records that and lets the main loop call the core.
 *
 * Safety contract: the core checks every value against the board limits before it calls a
 * gate or bias function, so a port never needs to clamp; a port may still refuse (and report
 * a fault) if its own hardware range is narrower.
 */
#ifndef NF_HAL_H
#define NF_HAL_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

/* hal_capabilities() bits, reported to the host in the HELLO reply. */
#define NF_CAP_VIRTUAL_TIME 0x01u /* analog side runs on simulated time; WAIT skips ahead */

/* ----- time ---------------------------------------------------------------------------- */
/* Monotonic time since boot. Never goes backwards. */
uint64_t hal_time_ns(void);
/* Busy-wait (used for TIA settling after a gain change). Virtual-time ports advance time. */
void hal_delay_ns(uint64_t ns);
/* Host WAIT: gates are at 0 V; virtual-time ports let the simulated analog side age by ns at
 * once (the firmware's own clock need not jump), real ports return at once (the host lets the
 * real time pass). */
void hal_idle_ns(uint64_t ns);
uint8_t hal_capabilities(void);

/* ----- one-shot pulse timer ------------------------------------------------------------ */
/* Arm the timer to expire ns from now (re-arming replaces the previous deadline). When it
 * expires the port calls nf_core_timer_expired(). Virtual-time ports may expire it at once by
 * advancing their clock to the deadline. */
void hal_timer_start_ns(uint64_t ns);
/* Disarm; an expiry not yet delivered is dropped too. (The core tolerates a late or early
 * expiry anyway: it re-checks the time and re-arms.) */
void hal_timer_cancel(void);

/* ----- host link ----------------------------------------------------------------------- */
/* Queue bytes to the host (UART / USB / pty). It may wait briefly for room, but like a UART
 * it must not hold the core up for long when the host stops reading: drop the bytes instead
 * (the host retries), so pulses end and the watchdog keeps running. */
void hal_uart_write(const uint8_t *buf, size_t n);

/* ----- analog side --------------------------------------------------------------------- */
/* Gate DAC output of one channel. With the channel's switch open the gate stays at 0 V; the
 * core may leave a DAC at a pulse amplitude behind an open switch while frames stream (it
 * zeroes them all after a short pause). A DAC changes with its switch closed only to step a
 * transfer sweep from one point to the next. */
void hal_gate_set_mv(uint16_t channel, int32_t mv);
/* All pulse switches at once (one latch): bit (ch % 8) of closed[ch / 8] = channel ch closed,
 * i.e. its gate follows its DAC output. Open = gate held at 0 V. */
void hal_switch_set(const uint8_t *closed);
/* Common drain bias V_ds. */
void hal_bias_set_mv(int32_t mv);
/* TIA gain index of every channel at once (gain_index[ch], 0 = lowest gain). */
void hal_tia_set_gains(const uint8_t *gain_index);
/* One simultaneous conversion of every channel: codes[ch] two's complement, full scale
 * +-2^(NF_ADC_BITS-1) = +-NF_ADC_RANGE_MV. Positive code = current into the drain.
 * Returns false on a hardware fault (no data). */
bool hal_adc_convert(int32_t *codes);

/* ----- MCU watchdog -------------------------------------------------------------------- */
/* Feed the MCU's own watchdog (resets the MCU, gates at 0 V, if the firmware hangs). */
void hal_wdt_kick(void);

#endif /* NF_HAL_H */
