/* The analog part of hal.h (gate DACs, pulse switches, drain bias, TIA gains, ADCs) for every
 * port whose board is a neuroflow board: the real one (SPI registers under spi_bus.h) and the
 * emulated ones (the analog bridge under spi_bus.h). */
#include <stdbool.h>

#include "analog_board.h"
#include "hal.h"
#include "spi_bus.h"

static bool gate_fault;
static bool board_ready;

/* The first analog call sets up the parts (spans, gains, everything at 0 V): the core's own
 * init reaches the hardware only through these functions, so no port can forget it. */
static void ready(void)
{
    if (!board_ready) {
        board_ready = true;
        nf_board_init();
    }
}

void hal_gate_set_mv(uint16_t channel, int32_t mv)
{
    ready();
    if (mv != 0) {
        nf_port_hold_clock(); /* the staged codes and the edge that follows share one instant */
    }
    /* A pulse amplitude behind an open switch matters only once the switch closes, and the
     * core always latches the switches after staging amplitudes: it is staged, and the whole
     * frame's codes go out as one bus batch just before the edge. A 0 V code with nothing
     * staged (the core zeroing idle DACs, after which no edge may come) is written at once. */
    bool stage = mv != 0 || nf_board_staged_gates() > 0;
    /* the core checked the limit; a refusal here means a core bug, so keep the gate at 0 V */
    if (channel >= NF_BOARD_CHANNELS ||
        (stage ? nf_board_stage_gate_mv((uint8_t)channel, mv) : nf_board_set_gate_mv((uint8_t)channel, mv)) != 0) {
        gate_fault = true;
        if (channel < NF_BOARD_CHANNELS) {
            nf_board_set_gate_mv((uint8_t)channel, 0);
        }
    }
    nf_bus_flush();
}

/* Ports with a simulated analog side override this to hold their clock still from the
 * moment a gate is about to be driven until the core's operation is over, so pulse widths
 * are exact in virtual time whatever the emulator's speed. */
__attribute__((weak)) void nf_port_hold_clock(void)
{
}

/* A bus that holds no writes (the real board's SPI) needs no flush; the bridge client
 * defines its own. */
__attribute__((weak)) void nf_bus_flush(void)
{
}

void hal_switch_set(const uint8_t *closed)
{
    ready();
    uint32_t mask = 0;
    for (uint16_t ch = 0; ch < NF_BOARD_CHANNELS && ch < 32; ch++) {
        if (closed[ch / 8] >> (ch % 8) & 1u) {
            mask |= 1u << ch;
        }
    }
    if (mask) {
        nf_port_hold_clock(); /* before the edge is stamped */
    }
    nf_board_set_switches(mask);
    nf_bus_flush();
}

void hal_bias_set_mv(int32_t mv)
{
    ready();
    if (nf_board_set_vds_mv(mv) != 0) {
        gate_fault = true;
        nf_board_set_vds_mv(0);
    }
    nf_bus_flush();
}

void hal_tia_set_gains(const uint8_t *gain_index)
{
    ready();
    nf_board_set_gains(gain_index);
    nf_bus_flush();
}

bool hal_adc_convert(int32_t *codes)
{
    ready();
    int16_t raw[NF_BOARD_CHANNELS];
    int fault = nf_board_convert(raw);
    nf_bus_flush(); /* a failed read may leave a request behind */
    if (fault != 0) {
        return false;
    }
    for (uint16_t ch = 0; ch < NF_BOARD_CHANNELS; ch++) {
        codes[ch] = raw[ch];
    }
    return true;
}

bool nf_board_fault(void)
{
    return gate_fault;
}
