/* param_file.h - joint_fw's parameter file: one "name value" per line (an '=' between them is
 * allowed), names as jfw_param_name() gives them, values decimal with at most 6 fractional
 * digits ("300", "-2.0", "0.001"); '#' starts a comment. Every field without a default in the
 * core (jfw_param_default) must be given, none twice; each value within its field's range
 * (jfw_param_range; derived limits are jfw_params_load's, on START). Parsed without float:
 * value * 10^6 exactly. */
#ifndef FJ_PARAM_FILE_H
#define FJ_PARAM_FILE_H

#include <stddef.h>

#include "jointfw.h"

#define PF_LINE_MAX 511              /* longest line (without its newline) */
#define PF_FILE_MAX (1024 * 1024)    /* largest file pf_load_file reads */

/* Parses text[0..len) (need not be NUL-terminated; a NUL byte ends its line's content) over
 * *defaults: a field with a default in the core's table (jfw_param_default) that the text does
 * not give keeps its value in *defaults (joint_fw passes jfw_node_params_defaults of its mode, so
 * a paced driver's file without the watchdog fields holds JFW_NODE_PACED_WD_PERIODS); NULL: the
 * table's defaults (jfw_params_defaults). On success writes the block to *out and
 * returns 0; otherwise *out is untouched, err holds one line naming `source` (the file name in
 * messages), the line and the problem, and the return value is the line number (>= 1) or -1 when
 * no line applies (a missing parameter). Pure: no I/O, no allocation, no global state. */
int pf_parse(const char *text, size_t len, const char *source, const jfw_params_t *defaults, jfw_params_t *out,
             char *err, size_t errlen);

/* Reads the file at path (at most PF_FILE_MAX bytes) and pf_parse()s it over *defaults. Returns
 * as pf_parse, and -1 with the reason in err when the file cannot be read. */
int pf_load_file(const char *path, const jfw_params_t *defaults, jfw_params_t *out, char *err, size_t errlen);

/* The block in the parser's own format: a comment line, then every field as "name value" in
 * index order, the exact micro-units ("-6.300000"), so that pf_parse gives it back bit for bit.
 * Returns the length written (NUL-terminated), or -1 if buf is too small (PF_FORMAT_MAX fits). */
#define PF_FORMAT_MAX (JFW_N_PARAMS * 80 + 128)
int pf_format(const jfw_params_t *p, char *buf, size_t len);

/* Writes pf_format(p) to path atomically: a temporary file in the same directory, fsync, rename
 * over path, fsync of the directory (a crash leaves the old file or the new one, never half of
 * one). The file keeps its mode (a new one is 0600). A symlink at path is followed: its target is
 * replaced, the link kept; a dangling symlink is refused (ENOENT). A write that makes no progress
 * is EIO. The text is parsed back first: a block that would not load (a field outside its range,
 * e.g. the factory block's control parameters 0) or does not read back bit for bit is not
 * written. Returns 0; on failure err holds one line and the return value is errno of the failed
 * call (> 0; a failed directory fsync after the rename too: the file is in place then), or
 * -(1 + field index) for the first field that would not load or read back. */
int pf_store_file(const char *path, const jfw_params_t *p, char *err, size_t errlen);

#endif
