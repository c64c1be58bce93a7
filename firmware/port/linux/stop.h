/* stop.h - how the port's programs (joint_fw, can_log, can_pingpong) end: SIGINT or SIGTERM sets
 * one flag that their loops test. Installed without SA_RESTART, so a blocking poll, recv, recvmmsg
 * or clock_nanosleep returns EINTR and the loop sees the flag at once. */
#ifndef FJ_STOP_H
#define FJ_STOP_H

#include <signal.h>

extern volatile sig_atomic_t stop_requested;

/* SIGINT and SIGTERM set stop_requested. 0, or -1 if a handler could not be installed. */
int stop_on_signals(void);

#endif
