/* USB device interface of the neuroflow-r1 board (not implemented in this port yet).
 *
 * The STM32G474's full-speed USB device peripheral is wired to the board's USB-C connector.
 * A USB stack for it (e.g. TinyUSB's stm32_fsdev driver) plugs in here and must provide:
 *   - device descriptor with NF_BOARD_USB_VID / NF_BOARD_USB_PID from board.h, manufacturer
 *     and product strings from the board file, the MCU's 96-bit UID as serial number;
 *   - interface 0/1: CDC-ACM, the host protocol as a byte stream (serial:///dev/ttyACM0);
 *   - interface 2: vendor class with one bulk OUT and one bulk IN endpoint (64 bytes), the
 *     same byte stream for usb://VID:PID (pyusb);
 *   - every received byte handed to nf_core_rx() from the main loop (not from the USB IRQ),
 *     and hal_uart_write() routed to whichever interface the host opened last.
 * Until then the host protocol runs on USART2 (the debug probe's virtual COM port).
 */
#ifndef NF_STM32G4_USB_CDC_H
#define NF_STM32G4_USB_CDC_H

#include <stddef.h>
#include <stdint.h>

void nf_usb_init(void);
/* Bytes received on either interface since the last call (main-loop context). */
size_t nf_usb_take(uint8_t *buf, size_t max);
void nf_usb_write(const uint8_t *buf, size_t n);
int nf_usb_connected(void);

#endif
