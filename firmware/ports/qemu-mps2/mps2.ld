/* mps2-an385 / an386: 4 MB code SSRAM at 0x00000000 (QEMU boots the vector table there),
 * 4 MB data SSRAM at 0x20000000. */
MEMORY
{
    CODE (rx)  : ORIGIN = 0x00000000, LENGTH = 4M
    DATA (rwx) : ORIGIN = 0x20000000, LENGTH = 4M
}

_stack_size = 64K;
ENTRY(nf_reset_handler)

SECTIONS
{
    .vectors : { KEEP(*(.vectors)) } > CODE
    .text :
    {
        *(.text*)
        *(.rodata*)
        . = ALIGN(4);
        KEEP(*(.init)) KEEP(*(.fini))
        __preinit_array_start = .; KEEP(*(.preinit_array)) __preinit_array_end = .;
        __init_array_start = .; KEEP(*(SORT(.init_array.*))) KEEP(*(.init_array)) __init_array_end = .;
        __fini_array_start = .; KEEP(*(.fini_array)) __fini_array_end = .;
    } > CODE
    .ARM.exidx : { *(.ARM.exidx* .gnu.linkonce.armexidx.*) } > CODE
    . = ALIGN(4);
    _data_load = .;
    .data : AT(_data_load)
    {
        _data_start = .;
        *(.data*)
        . = ALIGN(4);
        _data_end = .;
    } > DATA
    .bss (NOLOAD) :
    {
        _bss_start = .;
        *(.bss*) *(COMMON)
        . = ALIGN(4);
        _bss_end = .;
        __bss_start__ = _bss_start;
        __bss_end__ = _bss_end;
    } > DATA
    /* Heap and stack are symbols, not sections: a NOLOAD section with an LMA in CODE would
       make QEMU's ELF loader zero-fill the code it just loaded. */
    . = ALIGN(8);
    end = .;
    _end = .;
    __end__ = .;
    _stack_top = ORIGIN(DATA) + LENGTH(DATA);
    __HeapLimit = _stack_top - _stack_size;
}
