/* board.h - the seam between the Cortex-M4 port's application (pil_main.c) and the hardware,
 * as port/linux/node_bus.h is the Linux port's: the control-period timer, a cycle-level time
 * stamp, the vector channel and the exit. board_mps2_an386.c implements it for QEMU's mps2-an386
 * (SysTick, semihosting files); board_host.c for the build machine (callgrind). A real MCU port
 * (STM32G4 with FDCAN) adds its board_*.c (SysTick or a TIM as the period, DWT->CYCCNT as the
 * stamp, the FDCAN driver and the flash parameter store); core/ and node/ do not change. */
#ifndef BOARD_H
#define BOARD_H

#include <stddef.h>
#include <stdint.h>

#define BOARD_EXIT_FAULT 99

void board_init(void);
/* Ends the program (the emulator exits with the code); never returns. */
void board_exit(int code) __attribute__((noreturn));

/* The control period: start the timer with this period, then board_wait_period() returns once
 * per period (sleeping in between). board_periods() counts the elapsed periods (the timer
 * interrupt's count). */
int board_period_start(uint32_t period_us);
void board_wait_period(void);
uint32_t board_periods(void);
/* The timer interrupt (the vector table's SysTick entry on a Cortex-M). */
void SysTick_Handler(void);

/* A time stamp of the timer's resolution, counting up, wrapping at board_stamp_modulus();
 * the difference of two stamps taken within one period is the time between them in timer
 * ticks. board_stamp_hz(): ticks per second of the timer clock. */
uint32_t board_stamp(void);
uint32_t board_stamp_modulus(void);
uint32_t board_stamp_hz(void);

/* The vector channel: the inputs are read from one stream, the outputs written to another
 * (semihosting files on the emulated board). 0 on success. */
int board_open_vectors(void);
size_t board_read(void *buf, size_t bytes);
int board_write(const void *buf, size_t bytes);
void board_close_vectors(void);
/* A line of text on the console (semihosting stdout). */
void board_log(const char *text);

#endif
