/* ARM semihosting (the debug channel QEMU answers on the host when started with
 * `-semihosting-config enable=on,target=native`): used by the emulated board to reach the
 * analog bridge through two host pipes, one system call per message instead of one emulated
 * UART byte at a time. Never linked into an image that runs without semihosting: a BKPT
 * 0xAB there is a fault. */
#ifndef NF_QEMU_SEMIHOST_H
#define NF_QEMU_SEMIHOST_H

#include <stddef.h>
#include <stdint.h>

/* The `arg=` words of -semihosting-config, space-separated, NUL-terminated; 0 or -1. */
int nf_sh_cmdline(char *buf, int size);
/* Opens a host path for reading (write = 0) or writing; a handle, or -1. */
int nf_sh_open(const char *path, int write);
/* Bytes not written / not read (0 = all; for read, n = end of file). */
int nf_sh_write(int handle, const uint8_t *buf, size_t n);
int nf_sh_read(int handle, uint8_t *buf, size_t n);

#endif
