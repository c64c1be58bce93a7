/* board_host.c - board.h on the build machine: the same PIL application (pil_main.c) as a Linux
 * program, so that callgrind counts the x86-64 instructions of the very vectors the emulated
 * Cortex-M4 runs. No timer: the period is not waited for and the stamp is 0 (callgrind counts).
 * The vector files are argv[1] and argv[2] (pil_main.c passes them through board_args). */
#include <stdio.h>
#include <stdlib.h>

#include "board.h"

static FILE *vin, *vout;
static const char *in_path = "pil_in.bin", *out_path = "pil_out.bin";

void board_args(int argc, char **argv);
void board_args(int argc, char **argv)
{
    if (argc >= 3) {
        in_path = argv[1];
        out_path = argv[2];
    }
}

int pil_run(void);
int main(int argc, char **argv)
{
    board_args(argc, argv);
    return pil_run();
}

void board_init(void) {}
void board_exit(int code) { exit(code); }
int board_period_start(uint32_t period_us) { (void)period_us; return 0; }
void board_wait_period(void) {}
uint32_t board_periods(void) { return 0u; }
void SysTick_Handler(void) {}
uint32_t board_stamp(void) { return 0u; }
uint32_t board_stamp_modulus(void) { return 1u; }
uint32_t board_stamp_hz(void) { return 1u; }

int board_open_vectors(void)
{
    vin = fopen(in_path, "rb");
    vout = fopen(out_path, "wb");
    return (vin && vout) ? 0 : -1;
}

size_t board_read(void *buf, size_t bytes) { return fread(buf, 1, bytes, vin); }
int board_write(const void *buf, size_t bytes) { return fwrite(buf, 1, bytes, vout) == bytes ? 0 : -1; }

void board_close_vectors(void)
{
    if (vin) {
        fclose(vin);
    }
    if (vout) {
        fclose(vout);
    }
}

void board_log(const char *text) { puts(text); }
