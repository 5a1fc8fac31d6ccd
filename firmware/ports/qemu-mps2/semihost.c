#include "semihost.h"

#define SYS_OPEN 0x01
#define SYS_WRITE 0x05
#define SYS_READ 0x06
#define SYS_GET_CMDLINE 0x15
#define MODE_RB 1
#define MODE_WB 5

static int call(int op, void *block)
{
    register int r0 __asm("r0") = op;
    register void *r1 __asm("r1") = block;
    __asm volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

int nf_sh_cmdline(char *buf, int size)
{
    uint32_t block[2] = {(uint32_t)(uintptr_t)buf, (uint32_t)size};
    return call(SYS_GET_CMDLINE, block);
}

int nf_sh_open(const char *path, int write)
{
    size_t len = 0;
    while (path[len]) {
        len++;
    }
    uint32_t block[3] = {(uint32_t)(uintptr_t)path, (uint32_t)(write ? MODE_WB : MODE_RB),
                         (uint32_t)len};
    return call(SYS_OPEN, block);
}

int nf_sh_write(int handle, const uint8_t *buf, size_t n)
{
    uint32_t block[3] = {(uint32_t)handle, (uint32_t)(uintptr_t)buf, (uint32_t)n};
    return call(SYS_WRITE, block);
}

int nf_sh_read(int handle, uint8_t *buf, size_t n)
{
    uint32_t block[3] = {(uint32_t)handle, (uint32_t)(uintptr_t)buf, (uint32_t)n};
    return call(SYS_READ, block);
}
