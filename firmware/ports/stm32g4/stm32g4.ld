/* STM32G474RE: 512 KB flash at 0x08000000; SRAM1 (80 KB) and SRAM2 (16 KB) are contiguous
 * at 0x20000000. */
MEMORY
{
    FLASH (rx) : ORIGIN = 0x08000000, LENGTH = 512K
    RAM (rwx)  : ORIGIN = 0x20000000, LENGTH = 96K
}

ENTRY(nf_reset_handler)

SECTIONS
{
    .vectors : { KEEP(*(.vectors)) } > FLASH
    .text :
    {
        *(.text*)
        *(.rodata*)
        . = ALIGN(4);
    } > FLASH
    .ARM.exidx : { *(.ARM.exidx*) } > FLASH
    . = ALIGN(4);
    _data_load = .;
    .data : AT(_data_load)
    {
        _data_start = .;
        *(.data*)
        . = ALIGN(4);
        _data_end = .;
    } > RAM
    .bss (NOLOAD) :
    {
        _bss_start = .;
        *(.bss*) *(COMMON)
        . = ALIGN(4);
        _bss_end = .;
    } > RAM
    _stack_top = ORIGIN(RAM) + LENGTH(RAM);
    /* at least 8 KB of stack must remain above .bss */
    ASSERT(_bss_end + 8K <= _stack_top, "RAM overflow: less than 8 KB left for the stack")
}
