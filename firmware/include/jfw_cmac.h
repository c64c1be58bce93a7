/* jfw_cmac.h - AES-128 (FIPS 197) and AES-CMAC (NIST SP 800-38B, RFC 4493): the authenticator of
 * the bus's command and status frames in the SecOC manner (issue 23). Portable C for the node
 * layer: no malloc, no float, no OS header; the caller owns every buffer.
 *
 * A key is expanded once (jfw_aes128_expand, 44 words of round keys) and the CMAC subkeys K1, K2
 * derived from it once (jfw_cmac_init); a MAC is then one AES block per 16 bytes of message, the
 * last one xored with K1 (a full block) or padded 10* and xored with K2. A receiver compares a
 * truncated MAC with jfw_ct_equal, whose time does not depend on where the bytes differ.
 *
 * Timing: the S-box is a 256-byte table indexed by secret-dependent bytes. On a Cortex-M4 core
 * without caches a table load takes the same cycles for every index, but a part's flash
 * accelerator (an STM32's ART cache) does not: a port that must resist timing puts SBOX in SRAM. On
 * a host CPU with caches the time depends on the index, which matters to an attacker who can time
 * the host, not the bus. The comparison of a received MAC is constant-time everywhere.
 *
 * Checked in tests/test_fw_cmac.py against FIPS 197 appendix C.1, the four examples of RFC 4493
 * section 4 (= SP 800-38B D.1) and the `cryptography` package's CMAC on random keys and lengths.
 *
 * This header is parsed by cffi (host/control/fw.py) after `gcc -E -P -DJFW_CDEF`: plain declarations.
 */
#ifndef JFW_CMAC_H
#define JFW_CMAC_H

#ifndef JFW_CDEF
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#endif

#define JFW_AES_BLOCK_BYTES 16
#define JFW_AES128_KEY_BYTES 16
#define JFW_AES128_ROUND_KEY_WORDS 44

typedef struct {
    /* the 11 round keys of FIPS 197 5.2, a column a word: key byte 4c + r in bits 8r..8r+7 of w[c] */
    uint32_t rk[JFW_AES128_ROUND_KEY_WORDS];
} jfw_aes128_t;

typedef struct {
    jfw_aes128_t aes;
    uint8_t k1[JFW_AES_BLOCK_BYTES];             /* RFC 4493 2.3: for a last block that is full */
    uint8_t k2[JFW_AES_BLOCK_BYTES];             /* ... and for one that is padded */
} jfw_cmac_t;

/* FIPS 197 5.2: the round keys of a 16-byte key. */
void jfw_aes128_expand(jfw_aes128_t *aes, const uint8_t key[JFW_AES128_KEY_BYTES]);

/* FIPS 197 5.1: one block, in and out may be the same buffer. */
void jfw_aes128_encrypt(const jfw_aes128_t *aes, const uint8_t in[JFW_AES_BLOCK_BYTES],
                        uint8_t out[JFW_AES_BLOCK_BYTES]);

/* RFC 4493 2.3: the key's round keys and subkeys K1, K2. */
void jfw_cmac_init(jfw_cmac_t *c, const uint8_t key[JFW_AES128_KEY_BYTES]);

/* RFC 4493 2.4: the 16-byte MAC of msg[0..len) (len 0 allowed, msg may then be NULL). */
void jfw_cmac(const jfw_cmac_t *c, const uint8_t *msg, size_t len, uint8_t mac[JFW_AES_BLOCK_BYTES]);

/* true iff a[0..n) == b[0..n); the time depends on n only. */
bool jfw_ct_equal(const uint8_t *a, const uint8_t *b, size_t n);

#endif
