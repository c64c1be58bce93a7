/* startup.c - reset and vector table of the Cortex-M4 port: the first code that runs.
 *
 * Reset_Handler copies .data from its load address, zeroes .bss, lets the board initialise
 * (board_init: the semihosting console on the emulated board, clocks and peripherals on a real
 * MCU) and runs main(); the board decides what returning from main means (board_exit). Every
 * exception but SysTick, which the board owns as the control-period timer, stops in
 * Default_Handler. */
#include <stdint.h>

#include "board.h"

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;
int main(void);

void Reset_Handler(void);
void Default_Handler(void);

void Reset_Handler(void)
{
    const uint32_t *src = &_sidata;
    for (uint32_t *dst = &_sdata; dst < &_edata;) {
        *dst++ = *src++;
    }
    for (uint32_t *dst = &_sbss; dst < &_ebss;) {
        *dst++ = 0u;
    }
    board_init();
    board_exit(main());
}

void Default_Handler(void)
{
    board_exit(BOARD_EXIT_FAULT);
}

/* newlib's init/fini arrays call these (no crt0: -nostartfiles); `used`, because newlib is not
 * part of the image's link-time optimisation, which would otherwise drop them */
void _init(void);
void _fini(void);
__attribute__((used)) void _init(void) {}
__attribute__((used)) void _fini(void) {}

typedef void (*vector_t)(void);

/* ARMv7-M: initial SP, then the 15 system exceptions (0: reserved) */
__attribute__((section(".vectors"), used))
static const vector_t vectors[16] = {
    (vector_t)(uintptr_t)&_estack,
    Reset_Handler,
    Default_Handler,      /* NMI */
    Default_Handler,      /* HardFault */
    Default_Handler,      /* MemManage */
    Default_Handler,      /* BusFault */
    Default_Handler,      /* UsageFault */
    0, 0, 0, 0,
    Default_Handler,      /* SVCall */
    Default_Handler,      /* DebugMonitor */
    0,
    Default_Handler,      /* PendSV */
    SysTick_Handler,
};
