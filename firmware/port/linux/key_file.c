/* key_file.c - see key_file.h. */
#define _GNU_SOURCE
#include "key_file.h"

#include <ctype.h>
#include <errno.h>
#include <stdio.h>
#include <string.h>
#include <fcntl.h>
#include <stdlib.h>
#include <sys/random.h>
#include <sys/stat.h>
#include <unistd.h>

static int hex_digit(int c)
{
    if (c >= '0' && c <= '9') {
        return c - '0';
    }
    c = tolower(c);
    return c >= 'a' && c <= 'f' ? c - 'a' + 10 : -1;
}

/* 0: v is 32 hex digits, into out[16]. */
static int parse_key(const char *v, uint8_t out[JFW_AES128_KEY_BYTES])
{
    for (int i = 0; i < JFW_AES128_KEY_BYTES; i++) {
        int hi = hex_digit((unsigned char)v[2 * i]);
        int lo = hi < 0 ? -1 : hex_digit((unsigned char)v[2 * i + 1]);
        if (lo < 0) {
            return -1;
        }
        out[i] = (uint8_t)(hi << 4 | lo);
    }
    return v[2 * JFW_AES128_KEY_BYTES] == '\0' ? 0 : -1;
}

int kf_load_file(const char *path, jfw_node_keys_t *keys, char *err, size_t err_len)
{
    FILE *f = fopen(path, "r");
    if (f == NULL) {
        snprintf(err, err_len, "key file %s: %s", path, strerror(errno));
        return -1;
    }
    struct stat st;
    if (fstat(fileno(f), &st) != 0) {
        snprintf(err, err_len, "key file %s: %s", path, strerror(errno));
        fclose(f);
        return -1;
    }
    if ((st.st_mode & (S_IRWXG | S_IRWXO)) != 0) {
        snprintf(err, err_len, "key file %s: readable by others (mode %03o): chmod 600 it", path,
                 (unsigned)(st.st_mode & 0777));
        fclose(f);
        return -1;
    }
    char line[256];
    int seen_drive = 0;
    int seen_cycle = 0;
    int lineno = 0;
    int rc = 0;
    while (rc == 0 && fgets(line, sizeof line, f) != NULL) {
        lineno++;
        if (strchr(line, '\n') == NULL && !feof(f)) {
            snprintf(err, err_len, "key file %s line %d: longer than %zu characters", path, lineno, sizeof line - 2);
            rc = -1;
            break;
        }
        char *hash = strchr(line, '#');
        if (hash != NULL) {
            *hash = '\0';
        }
        char name[32];
        char value[80];
        char extra[2];
        for (char *p = line; *p != '\0'; p++) {
            if (*p == '=') {
                *p = ' ';
            }
        }
        int n = sscanf(line, "%31s %79s %1s", name, value, extra);
        if (n <= 0) {
            continue;                     /* blank or comment */
        }
        uint8_t *dst = NULL;
        int *seen = NULL;
        if (n == 2 && strcmp(name, "drive_key") == 0) {
            dst = keys->drive_key;
            seen = &seen_drive;
        } else if (n == 2 && strcmp(name, "cycle_key") == 0) {
            dst = keys->cycle_key;
            seen = &seen_cycle;
        }
        if (dst == NULL) {
            snprintf(err, err_len, "key file %s line %d: expected 'drive_key = HEX' or 'cycle_key = HEX'", path, lineno);
            rc = -1;
        } else if (*seen) {
            snprintf(err, err_len, "key file %s line %d: %s given twice", path, lineno, name);
            rc = -1;
        } else if (parse_key(value, dst) != 0) {
            snprintf(err, err_len, "key file %s line %d: %s must be 32 hex digits (16 bytes)", path, lineno, name);
            rc = -1;
        } else {
            *seen = 1;
        }
    }
    fclose(f);
    if (rc == 0 && (!seen_drive || !seen_cycle)) {
        snprintf(err, err_len, "key file %s: %s missing", path, !seen_drive ? "drive_key" : "cycle_key");
        rc = -1;
    }
    return rc;
}

int kf_next_session(const char *keys_path, uint32_t *session, char *err, size_t err_len)
{
    char path[4096];
    char tmp[4096 + 8];
    if (snprintf(path, sizeof path, "%s.session", keys_path) >= (int)sizeof path ||
        snprintf(tmp, sizeof tmp, "%s.tmp", path) >= (int)sizeof tmp) {
        snprintf(err, err_len, "key file %s: path too long", keys_path);
        return -1;
    }
    uint32_t base = 0;
    FILE *f = fopen(path, "r");
    if (f != NULL) {
        unsigned long v = 0;
        int n = fscanf(f, "%lu", &v);
        fclose(f);
        if (n != 1 || v > 0xFFFFFFFFul) {
            snprintf(err, err_len, "session file %s: not a 32-bit number", path);
            return -1;
        }
        base = (uint32_t)v;
    } else if (errno == ENOENT) {
        /* the first power-up: a random start in the lower half, so that sessions go up for a long time */
        if (getrandom(&base, sizeof base, 0) != (ssize_t)sizeof base) {
            snprintf(err, err_len, "session file %s: getrandom: %s", path, strerror(errno));
            return -1;
        }
        base = (base >> 1) & ~(KF_SESSIONS_PER_BOOT - 1u);
    } else {
        snprintf(err, err_len, "session file %s: %s", path, strerror(errno));
        return -1;
    }
    if (base > 0xFFFFFFFFu - KF_SESSIONS_PER_BOOT) {
        snprintf(err, err_len, "session file %s: the sessions are used up: provision new keys", path);
        return -1;
    }
    int fd = open(tmp, O_WRONLY | O_CREAT | O_TRUNC, 0600);
    if (fd < 0) {
        snprintf(err, err_len, "session file %s: %s", tmp, strerror(errno));
        return -1;
    }
    char text[16];
    int len = snprintf(text, sizeof text, "%lu\n", (unsigned long)(base + KF_SESSIONS_PER_BOOT));
    bool ok = write(fd, text, (size_t)len) == len && fsync(fd) == 0;
    ok = (close(fd) == 0) && ok;
    if (!ok || rename(tmp, path) != 0) {
        snprintf(err, err_len, "session file %s: %s", path, strerror(errno));
        unlink(tmp);
        return -1;
    }
    *session = base;
    return 0;
}
