/* mps2_an386.ld - memory map of QEMU's mps2-an386 (Arm MPS2 FPGA image AN386: Cortex-M4).
 * Code in the 4 MiB ZBT SSRAM at 0 (the "flash" of this board: QEMU loads the ELF there), data
 * and stack in the 4 MiB SSRAM at 0x20000000. A real MCU port (STM32G4: 512 KiB flash at
 * 0x08000000, 128 KiB SRAM at 0x20000000) writes its own script with the same sections. */
ENTRY(Reset_Handler)

MEMORY
{
    FLASH (rx)  : ORIGIN = 0x00000000, LENGTH = 4M
    RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 4M
}

_estack = ORIGIN(RAM) + LENGTH(RAM);

SECTIONS
{
    .text :
    {
        KEEP(*(.vectors))
        *(.text*)
        *(.rodata*)
        . = ALIGN(4);
    } > FLASH

    .ARM.exidx : { *(.ARM.exidx* .gnu.linkonce.armexidx.*) } > FLASH

    .init_array : { KEEP(*(SORT(.init_array.*))) KEEP(*(.init_array)) } > FLASH
    .fini_array : { KEEP(*(SORT(.fini_array.*))) KEEP(*(.fini_array)) } > FLASH

    _sidata = LOADADDR(.data);
    .data :
    {
        _sdata = .;
        *(.data*)
        . = ALIGN(4);
        _edata = .;
    } > RAM AT > FLASH

    .bss (NOLOAD) :
    {
        _sbss = .;
        *(.bss*)
        *(COMMON)
        . = ALIGN(8);
        _ebss = .;
    } > RAM

    /* newlib's _sbrk grows the heap from here (the semihosting stdio buffers) */
    end = .;
    _end = .;
}
