/* board_mps2_an386.c - board.h for QEMU's mps2-an386 (Cortex-M4, 25 MHz system clock).
 *
 * Control period: SysTick on the processor clock (CSR = CLKSOURCE | TICKINT | ENABLE), one
 * interrupt per period; the stamp is SysTick's down-counter turned up. Under QEMU with
 * `-icount shift=0` one guest instruction is 1 ns of virtual time, so one SysTick tick (40 ns)
 * is 40 instructions: a stamp difference counts instructions, not cycles (README.md "PIL").
 * Vectors: semihosting files pil_in.bin / pil_out.bin in QEMU's working directory (newlib's
 * rdimon: fopen/fread/fwrite trap to the host), the console is semihosting stdout. */
#include <stdio.h>
#include <stdlib.h>

#include "board.h"

#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)
#define SYST_CSR_ENABLE 1u
#define SYST_CSR_TICKINT 2u
#define SYST_CSR_CLKSOURCE 4u
#define SYST_RVR_MAX 0x00FFFFFFu
#define CPU_HZ 25000000u                  /* mps2-an386's SYSCLK in QEMU */

extern void initialise_monitor_handles(void);

static volatile uint32_t periods;
static uint32_t reload;
static FILE *vin, *vout;

void board_init(void)
{
    initialise_monitor_handles();
}

void board_exit(int code)
{
    exit(code);
}

int board_period_start(uint32_t period_us)
{
    uint64_t ticks = (uint64_t)period_us * (CPU_HZ / 1000000u);
    if (ticks < 2u || ticks - 1u > SYST_RVR_MAX) {
        return -1;
    }
    SYST_CSR = 0u;
    reload = (uint32_t)(ticks - 1u);
    SYST_RVR = reload;
    SYST_CVR = 0u;
    periods = 0u;
    SYST_CSR = SYST_CSR_CLKSOURCE | SYST_CSR_TICKINT | SYST_CSR_ENABLE;
    return 0;
}

void SysTick_Handler(void)
{
    periods = periods + 1u;
}

void board_wait_period(void)
{
    uint32_t p = periods;
    while (periods == p) {
        __asm volatile("wfi");
    }
}

uint32_t board_periods(void) { return periods; }

uint32_t board_stamp(void) { return reload - SYST_CVR; }
uint32_t board_stamp_modulus(void) { return reload + 1u; }
uint32_t board_stamp_hz(void) { return CPU_HZ; }

int board_open_vectors(void)
{
    vin = fopen("pil_in.bin", "rb");
    vout = fopen("pil_out.bin", "wb");
    return (vin && vout) ? 0 : -1;
}

size_t board_read(void *buf, size_t bytes)
{
    return fread(buf, 1, bytes, vin);
}

int board_write(const void *buf, size_t bytes)
{
    return fwrite(buf, 1, bytes, vout) == bytes ? 0 : -1;
}

void board_close_vectors(void)
{
    if (vin) {
        fclose(vin);
    }
    if (vout) {
        fclose(vout);
    }
}

void board_log(const char *text)
{
    puts(text);
}
