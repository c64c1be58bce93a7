/* stop.c - the stop flag of the port's programs (stop.h). */
#define _POSIX_C_SOURCE 200809L   /* sigaction with -std=c11 */
#include "stop.h"

#include <string.h>

volatile sig_atomic_t stop_requested = 0;

static void on_signal(int sig)
{
    (void)sig;
    stop_requested = 1;
}

int stop_on_signals(void)
{
    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    if (sigaction(SIGINT, &sa, NULL) != 0 || sigaction(SIGTERM, &sa, NULL) != 0) {
        return -1;
    }
    return 0;
}
