/* key_file.h - the Linux port's key storage (issue 23): the drive's keys, provisioned into a file of
 * their own beside the parameter file, never written by PARAM STORE, never sent on the bus.
 *
 *   # flexjoint drive keys
 *   drive_key = 000102030405060708090a0b0c0d0e0f      (32 hex digits: this drive's key)
 *   cycle_key = ...                                     (the robot's cycle key, shared by the master)
 *
 * Both keys are required, each once; '#' starts a comment. host/canbus/secoc.py writes such a file
 * (write_drive_key_file) and the host's keyring (all drives' keys) from one set of keys. */
#ifndef FJ_KEY_FILE_H
#define FJ_KEY_FILE_H

#include <stddef.h>
#include <stdint.h>

#include "jfw_node.h"

/* 0 and *keys, or -1 with a one-line reason in err. A file readable by others than its owner is
 * refused: a key another user can read is no key. */
int kf_load_file(const char *path, jfw_node_keys_t *keys, char *err, size_t err_len);

/* The drive's sessions only go up (a host takes a session above the one it follows, never one
 * below: a recorded HEARTBEAT of an earlier power-up is then a replay). The next session base is
 * kept in `keys_path`.session: at every power-up it is read, KF_SESSIONS_PER_BOOT higher is
 * written back (atomically) and *session is the value read; its first value is random
 * (getrandom). 0, or -1 with a one-line reason in err. */
#define KF_SESSIONS_PER_BOOT 65536u      /* RESET_NODEs of one power-up: the node takes session + 1 each */
int kf_next_session(const char *keys_path, uint32_t *session, char *err, size_t err_len);

#endif
