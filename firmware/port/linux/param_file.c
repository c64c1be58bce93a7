/* param_file.c - see param_file.h. */
#define _GNU_SOURCE   /* mkstemp, fsync with -std=c11 */
#include "param_file.h"

#include <errno.h>
#include <fcntl.h>
#include <inttypes.h>
#include <limits.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

/* 0, -1 not a number, -2 finer than 1e-6 (not representable in micro-units) */
static int parse_micro(const char *s, int64_t *out)
{
    int neg = 0;
    if (*s == '-' || *s == '+') {
        neg = *s == '-';
        s++;
    }
    if (*s < '0' || *s > '9') {
        return -1;
    }
    int64_t ip = 0;
    while (*s >= '0' && *s <= '9') {
        if (ip > (INT64_MAX / 1000000 - 9) / 10) {
            return -1;
        }
        ip = ip * 10 + (*s - '0');
        s++;
    }
    int64_t frac = 0;
    int digits = 0;
    if (*s == '.') {
        s++;
        while (*s >= '0' && *s <= '9') {
            if (digits < 6) {
                frac = frac * 10 + (*s - '0');
                digits++;
            } else if (*s != '0') {
                return -2;
            }
            s++;
        }
    }
    if (*s != '\0') {
        return -1;
    }
    for (; digits < 6; digits++) {
        frac *= 10;
    }
    int64_t v = ip * 1000000 + frac;
    *out = neg ? -v : v;
    return 0;
}

static int32_t param_index(const char *name)
{
    for (int32_t i = 0; i < JFW_N_PARAMS; i++) {
        const char *nm = jfw_param_name(i);
        if (nm != NULL && strcmp(nm, name) == 0) {
            return i;
        }
    }
    return -1;
}

/* One line, already without its comment and with '=' and white space as blanks: 0 or -1 with
 * the message in err. */
static int parse_line(char *line, const char *src, int lineno, jfw_params_t *p, int *seen,
                      char *err, size_t errlen)
{
    char name[128];
    char value[128];
    char extra[8];
    int n = sscanf(line, "%127s %127s %7s", name, value, extra);
    if (n <= 0) {
        return 0;
    }
    if (n != 2) {
        snprintf(err, errlen, "%s:%d: expected 'name value'", src, lineno);
        return -1;
    }
    int32_t idx = param_index(name);
    if (idx < 0) {
        snprintf(err, errlen, "%s:%d: unknown parameter %s", src, lineno, name);
        return -1;
    }
    int64_t v;
    int pr = parse_micro(value, &v);
    if (pr != 0) {
        snprintf(err, errlen, "%s:%d: %s = %s: %s", src, lineno, name, value,
                 pr == -2 ? "more than 6 decimals" : "not a decimal number");
        return -1;
    }
    int64_t lo;
    int64_t hi;
    if (jfw_param_range(idx, &lo, &hi) == JFW_OK && (v < lo || v > hi)) {
        snprintf(err, errlen, "%s:%d: %s = %s outside [%" PRId64 ".%06" PRId64 ", %" PRId64
                 ".%06" PRId64 "] (micro-units %" PRId64 "..%" PRId64 ")", src, lineno, name, value,
                 lo / 1000000, (lo < 0 ? -lo : lo) % 1000000, hi / 1000000, (hi < 0 ? -hi : hi) % 1000000,
                 lo, hi);
        return -1;
    }
    if (seen[idx]) {
        snprintf(err, errlen, "%s:%d: %s given twice", src, lineno, name);
        return -1;
    }
    seen[idx] = 1;
    (void)jfw_param_set(p, idx, v);
    return 0;
}

int pf_parse(const char *text, size_t len, const char *source, const jfw_params_t *defaults, jfw_params_t *out,
             char *err, size_t errlen)
{
    const char *src = source != NULL ? source : "params";
    int seen[JFW_N_PARAMS];
    memset(seen, 0, sizeof seen);
    jfw_params_t p;
    /* limits and watchdog timeouts have defaults (the caller's, per mode); the rest must be given */
    if (defaults != NULL) {
        p = *defaults;
    } else {
        memset(&p, 0, sizeof p);
        jfw_params_defaults(&p);
    }
    size_t pos = 0;
    int lineno = 0;
    while (pos < len) {
        lineno++;
        size_t end = pos;
        while (end < len && text[end] != '\n') {
            end++;
        }
        if (end - pos > PF_LINE_MAX) {
            snprintf(err, errlen, "%s:%d: line longer than %d characters", src, lineno, PF_LINE_MAX);
            return lineno;
        }
        char line[PF_LINE_MAX + 1];
        memcpy(line, text + pos, end - pos);
        line[end - pos] = '\0';
        pos = end + 1;
        char *hash = strchr(line, '#');
        if (hash != NULL) {
            *hash = '\0';
        }
        for (char *c = line; *c != '\0'; c++) {
            if (*c == '=' || *c == '\t' || *c == '\r') {
                *c = ' ';
            }
        }
        if (parse_line(line, src, lineno, &p, seen, err, errlen) != 0) {
            return lineno;
        }
    }
    for (int32_t i = 0; i < JFW_N_PARAMS; i++) {
        int64_t dflt;
        if (!seen[i] && !jfw_param_default(i, &dflt)) {
            snprintf(err, errlen, "%s: parameter %s missing", src, jfw_param_name(i));
            return -1;
        }
    }
    *out = p;
    return 0;
}

int pf_load_file(const char *path, const jfw_params_t *defaults, jfw_params_t *out, char *err, size_t errlen)
{
    FILE *f = fopen(path, "rb");
    if (f == NULL) {
        snprintf(err, errlen, "cannot open %s: %s", path, strerror(errno));
        return -1;
    }
    char *buf = malloc(PF_FILE_MAX + 1);
    if (buf == NULL) {
        fclose(f);
        snprintf(err, errlen, "%s: out of memory", path);
        return -1;
    }
    size_t n = fread(buf, 1, PF_FILE_MAX + 1, f);
    int bad = ferror(f);
    fclose(f);
    int rc;
    if (bad) {
        snprintf(err, errlen, "cannot read %s", path);
        rc = -1;
    } else if (n > PF_FILE_MAX) {
        snprintf(err, errlen, "%s: larger than %d bytes", path, PF_FILE_MAX);
        rc = -1;
    } else {
        rc = pf_parse(buf, n, path, defaults, out, err, errlen);
    }
    free(buf);
    return rc;
}

int pf_format(const jfw_params_t *p, char *buf, size_t len)
{
    size_t pos = 0;
    int n = snprintf(buf, len, "# joint_fw parameter block (PARAM STORE), CRC-32 0x%08" PRIX32 "\n",
                     jfw_params_crc32(p));
    if (n < 0 || (size_t)n >= len) {
        return -1;
    }
    pos = (size_t)n;
    for (int32_t i = 0; i < JFW_N_PARAMS; i++) {
        int64_t v = 0;
        (void)jfw_param_get(p, i, &v);
        /* |v| as unsigned: exact for every int64, INT64_MIN included */
        uint64_t a = v < 0 ? (uint64_t)0 - (uint64_t)v : (uint64_t)v;
        n = snprintf(buf + pos, len - pos, "%s %s%" PRIu64 ".%06" PRIu64 "\n", jfw_param_name(i),
                     v < 0 ? "-" : "", a / 1000000u, a % 1000000u);
        if (n < 0 || (size_t)n >= len - pos) {
            return -1;
        }
        pos += (size_t)n;
    }
    return (int)pos;
}

/* The first field where a and b differ, -1 if none. */
static int32_t first_diff(const jfw_params_t *a, const jfw_params_t *b)
{
    for (int32_t i = 0; i < JFW_N_PARAMS; i++) {
        int64_t va = 0;
        int64_t vb = 0;
        (void)jfw_param_get(a, i, &va);
        (void)jfw_param_get(b, i, &vb);
        if (va != vb) {
            return i;
        }
    }
    return -1;
}

/* fsync of the directory holding path: the rename itself is durable only then. */
static int fsync_dir_of(const char *path)
{
    char dir[PATH_MAX];
    const char *slash = strrchr(path, '/');
    if (slash == NULL) {
        snprintf(dir, sizeof dir, ".");
    } else if (slash == path) {
        snprintf(dir, sizeof dir, "/");
    } else {
        size_t n = (size_t)(slash - path);
        if (n >= sizeof dir) {
            return ENAMETOOLONG;
        }
        memcpy(dir, path, n);
        dir[n] = '\0';
    }
    int dfd = open(dir, O_RDONLY | O_DIRECTORY | O_CLOEXEC);
    if (dfd < 0) {
        return errno;
    }
    int e = fsync(dfd) != 0 ? errno : 0;
    (void)close(dfd);
    return e;
}

int pf_store_file(const char *path, const jfw_params_t *p, char *err, size_t errlen)
{
    static char text[PF_FORMAT_MAX];
    int n = pf_format(p, text, sizeof text);
    if (n < 0) {
        snprintf(err, errlen, "%s: block does not format", path);
        return EOVERFLOW;
    }
    /* what is stored must boot: parse it back and compare before anything is written */
    jfw_params_t back;
    char perr[256];
    int line = pf_parse(text, (size_t)n, path, NULL, &back, perr, sizeof perr);
    int32_t diff = line == 0 ? first_diff(&back, p) : -1;
    if (line != 0 || diff >= 0) {
        /* the field: pf_format writes field i on line i + 2 (line 1 is the comment) */
        int32_t field = line != 0 ? (line >= 2 ? line - 2 : 0) : diff;
        if (line != 0) {
            snprintf(err, errlen, "not stored: %s", perr);
        } else {
            snprintf(err, errlen, "not stored: %s does not read back", jfw_param_name(field));
        }
        return -(1 + field);
    }
    /* A symlink is followed to its target, which is replaced (the link stays a link); a dangling
     * one is refused: there is no target to keep the mode of or to write beside. */
    char target[PATH_MAX];
    struct stat lst;
    const char *dst = path;
    if (lstat(path, &lst) == 0 && S_ISLNK(lst.st_mode)) {
        if (realpath(path, target) == NULL) {
            int e = errno;
            snprintf(err, errlen, "cannot store %s: symlink target: %s", path, strerror(e));
            return e;
        }
        dst = target;
    }
    struct stat st;
    const bool exists = stat(dst, &st) == 0;
    char tmp[PATH_MAX + 16];
    if (snprintf(tmp, sizeof tmp, "%s.tmp.XXXXXX", dst) >= (int)sizeof tmp) {
        snprintf(err, errlen, "%s: path too long", path);
        return ENAMETOOLONG;
    }
    int fd = mkstemp(tmp);
    if (fd < 0) {
        int e = errno;
        snprintf(err, errlen, "cannot create %s: %s", tmp, strerror(e));
        return e;
    }
    int e = 0;
    /* the file keeps its mode (mkstemp creates 0600; a new file stays 0600) */
    if (exists && fchmod(fd, st.st_mode & 07777) != 0) {
        e = errno;
    }
    size_t done = 0;
    while (done < (size_t)n && e == 0) {
        ssize_t w = write(fd, text + done, (size_t)n - done);
        if (w < 0 && errno != EINTR) {
            e = errno;
        } else if (w == 0) {
            e = EIO;   /* no progress and no error: give up instead of spinning */
        } else if (w > 0) {
            done += (size_t)w;
        }
    }
    if (e == 0 && fsync(fd) != 0) {
        e = errno;
    }
    if (close(fd) != 0 && e == 0) {
        e = errno;
    }
    if (e == 0 && rename(tmp, dst) != 0) {
        e = errno;
    }
    if (e != 0) {
        (void)unlink(tmp);
        snprintf(err, errlen, "cannot store %s: %s", path, strerror(e));
        return e;
    }
    e = fsync_dir_of(dst);
    if (e != 0) {
        /* the new file is in place; only its durability across a power loss is unknown */
        snprintf(err, errlen, "stored %s, but the directory sync failed: %s", path, strerror(e));
        return e;
    }
    return 0;
}
