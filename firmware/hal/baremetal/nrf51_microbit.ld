/* nrf51_microbit.ld - QEMU's `microbit` machine (nRF51822, Cortex-M0): 256 KB of flash at 0,
 * 16 KB of RAM at 0x20000000. The vector table sits at address 0, where the core boots. Used
 * by the Cortex-M0 tick benchmark (host/bench_firmware.py) with startup_mps2.c, whose reset
 * handler and semihosting exit are plain ARMv6-M code. */
ENTRY(nv_reset_handler)

MEMORY
{
    CODE (rx)  : ORIGIN = 0x00000000, LENGTH = 256K
    RAM  (rwx) : ORIGIN = 0x20000000, LENGTH = 16K
}

_stack_top = ORIGIN(RAM) + LENGTH(RAM);

SECTIONS
{
    .text : {
        KEEP(*(.vectors))
        *(.text*)
        *(.rodata*)
        . = ALIGN(4);
    } > CODE

    .ARM.exidx : { *(.ARM.exidx*) } > CODE

    _data_load = LOADADDR(.data);
    .data : {
        _data_start = .;
        *(.data*)
        . = ALIGN(4);
        _data_end = .;
    } > RAM AT > CODE

    .bss (NOLOAD) : {
        _bss_start = .;
        *(.bss*)
        *(COMMON)
        . = ALIGN(4);
        _bss_end = .;
    } > RAM

    . = ALIGN(8);
    end = .;            /* newlib's _sbrk heap starts here (printf's buffers) */
    _end = .;
    /* printf's heap and the tick's stack (nv_cpg_step: about 1.2 KB) need the rest */
    ASSERT(_stack_top - end >= 4096, "the bench image leaves under 4 KB of the microbit's RAM for heap and stack")
}
