/* cmac.c - AES-128 and AES-CMAC, see jfw_cmac.h. */
#include "jfw_cmac.h"

/* FIPS 197 figure 7 */
static const uint8_t SBOX[256] = {
    0x63, 0x7c, 0x77, 0x7b, 0xf2, 0x6b, 0x6f, 0xc5, 0x30, 0x01, 0x67, 0x2b, 0xfe, 0xd7, 0xab, 0x76,
    0xca, 0x82, 0xc9, 0x7d, 0xfa, 0x59, 0x47, 0xf0, 0xad, 0xd4, 0xa2, 0xaf, 0x9c, 0xa4, 0x72, 0xc0,
    0xb7, 0xfd, 0x93, 0x26, 0x36, 0x3f, 0xf7, 0xcc, 0x34, 0xa5, 0xe5, 0xf1, 0x71, 0xd8, 0x31, 0x15,
    0x04, 0xc7, 0x23, 0xc3, 0x18, 0x96, 0x05, 0x9a, 0x07, 0x12, 0x80, 0xe2, 0xeb, 0x27, 0xb2, 0x75,
    0x09, 0x83, 0x2c, 0x1a, 0x1b, 0x6e, 0x5a, 0xa0, 0x52, 0x3b, 0xd6, 0xb3, 0x29, 0xe3, 0x2f, 0x84,
    0x53, 0xd1, 0x00, 0xed, 0x20, 0xfc, 0xb1, 0x5b, 0x6a, 0xcb, 0xbe, 0x39, 0x4a, 0x4c, 0x58, 0xcf,
    0xd0, 0xef, 0xaa, 0xfb, 0x43, 0x4d, 0x33, 0x85, 0x45, 0xf9, 0x02, 0x7f, 0x50, 0x3c, 0x9f, 0xa8,
    0x51, 0xa3, 0x40, 0x8f, 0x92, 0x9d, 0x38, 0xf5, 0xbc, 0xb6, 0xda, 0x21, 0x10, 0xff, 0xf3, 0xd2,
    0xcd, 0x0c, 0x13, 0xec, 0x5f, 0x97, 0x44, 0x17, 0xc4, 0xa7, 0x7e, 0x3d, 0x64, 0x5d, 0x19, 0x73,
    0x60, 0x81, 0x4f, 0xdc, 0x22, 0x2a, 0x90, 0x88, 0x46, 0xee, 0xb8, 0x14, 0xde, 0x5e, 0x0b, 0xdb,
    0xe0, 0x32, 0x3a, 0x0a, 0x49, 0x06, 0x24, 0x5c, 0xc2, 0xd3, 0xac, 0x62, 0x91, 0x95, 0xe4, 0x79,
    0xe7, 0xc8, 0x37, 0x6d, 0x8d, 0xd5, 0x4e, 0xa9, 0x6c, 0x56, 0xf4, 0xea, 0x65, 0x7a, 0xae, 0x08,
    0xba, 0x78, 0x25, 0x2e, 0x1c, 0xa6, 0xb4, 0xc6, 0xe8, 0xdd, 0x74, 0x1f, 0x4b, 0xbd, 0x8b, 0x8a,
    0x70, 0x3e, 0xb5, 0x66, 0x48, 0x03, 0xf6, 0x0e, 0x61, 0x35, 0x57, 0xb9, 0x86, 0xc1, 0x1d, 0x9e,
    0xe1, 0xf8, 0x98, 0x11, 0x69, 0xd9, 0x8e, 0x94, 0x9b, 0x1e, 0x87, 0xe9, 0xce, 0x55, 0x28, 0xdf,
    0x8c, 0xa1, 0x89, 0x0d, 0xbf, 0xe6, 0x42, 0x68, 0x41, 0x99, 0x2d, 0x0f, 0xb0, 0x54, 0xbb, 0x16,
};

/* The state and the round keys are four 32-bit columns, byte r of a column in bits 8r..8r+7
 * (FIPS 197's s[r, c] in word c): SubBytes and ShiftRows become four table loads per column and
 * MixColumns a handful of word operations, where the byte-wise form took ~2,700 Cortex-M4
 * instructions a block (secoc_cost.c). */

static uint32_t load_col(const uint8_t *b)
{
    return (uint32_t)b[0] | (uint32_t)b[1] << 8 | (uint32_t)b[2] << 16 | (uint32_t)b[3] << 24;
}

static void store_col(uint8_t *b, uint32_t w)
{
    b[0] = (uint8_t)w;
    b[1] = (uint8_t)(w >> 8);
    b[2] = (uint8_t)(w >> 16);
    b[3] = (uint8_t)(w >> 24);
}

static uint32_t rotr8(uint32_t w)
{
    return w >> 8 | w << 24;
}

static uint32_t sub_word(uint32_t w)
{
    return (uint32_t)SBOX[w & 0xFFu] | (uint32_t)SBOX[(w >> 8) & 0xFFu] << 8 |
           (uint32_t)SBOX[(w >> 16) & 0xFFu] << 16 | (uint32_t)SBOX[w >> 24] << 24;
}

/* FIPS 197 4.2.1: multiplication by x in GF(2^8) of the four bytes at once, without a branch on
 * the (secret) top bits */
static uint32_t xtime4(uint32_t w)
{
    return ((w & 0x7F7F7F7Fu) << 1) ^ (((w >> 7) & 0x01010101u) * 0x1Bu);
}

void jfw_aes128_expand(jfw_aes128_t *aes, const uint8_t key[JFW_AES128_KEY_BYTES])
{
    uint32_t *w = aes->rk;
    for (unsigned i = 0; i < 4u; i++) {
        w[i] = load_col(key + 4u * i);
    }
    uint32_t rcon = 0x01;
    for (unsigned i = 4; i < JFW_AES128_ROUND_KEY_WORDS; i++) {
        uint32_t t = w[i - 1u];
        if (i % 4u == 0u) {             /* RotWord, SubWord, Rcon (5.2) */
            t = sub_word(rotr8(t)) ^ rcon;
            rcon = xtime4(rcon);
        }
        w[i] = w[i - 4u] ^ t;
    }
}

void jfw_aes128_encrypt(const jfw_aes128_t *aes, const uint8_t in[JFW_AES_BLOCK_BYTES],
                        uint8_t out[JFW_AES_BLOCK_BYTES])
{
    const uint32_t *rk = aes->rk;
    uint32_t s0 = load_col(in) ^ rk[0], s1 = load_col(in + 4) ^ rk[1];
    uint32_t s2 = load_col(in + 8) ^ rk[2], s3 = load_col(in + 12) ^ rk[3];
    for (unsigned round = 1; round <= 10u; round++) {
        /* SubBytes and ShiftRows (5.1.1, 5.1.2): byte r of column c from column c + r */
        uint32_t t0 = (uint32_t)SBOX[s0 & 0xFFu] | (uint32_t)SBOX[(s1 >> 8) & 0xFFu] << 8 |
                      (uint32_t)SBOX[(s2 >> 16) & 0xFFu] << 16 | (uint32_t)SBOX[s3 >> 24] << 24;
        uint32_t t1 = (uint32_t)SBOX[s1 & 0xFFu] | (uint32_t)SBOX[(s2 >> 8) & 0xFFu] << 8 |
                      (uint32_t)SBOX[(s3 >> 16) & 0xFFu] << 16 | (uint32_t)SBOX[s0 >> 24] << 24;
        uint32_t t2 = (uint32_t)SBOX[s2 & 0xFFu] | (uint32_t)SBOX[(s3 >> 8) & 0xFFu] << 8 |
                      (uint32_t)SBOX[(s0 >> 16) & 0xFFu] << 16 | (uint32_t)SBOX[s1 >> 24] << 24;
        uint32_t t3 = (uint32_t)SBOX[s3 & 0xFFu] | (uint32_t)SBOX[(s0 >> 8) & 0xFFu] << 8 |
                      (uint32_t)SBOX[(s1 >> 16) & 0xFFu] << 16 | (uint32_t)SBOX[s2 >> 24] << 24;
        if (round < 10u) {
            /* MixColumns (5.1.3): out_r = 2 (a_r ^ a_r+1) ^ a_r+1 ^ a_r+2 ^ a_r+3, a_r+1 = rotr8 */
            uint32_t r0 = rotr8(t0), r1 = rotr8(t1), r2 = rotr8(t2), r3 = rotr8(t3);
            t0 = xtime4(t0 ^ r0) ^ r0 ^ rotr8(r0) ^ rotr8(rotr8(r0));
            t1 = xtime4(t1 ^ r1) ^ r1 ^ rotr8(r1) ^ rotr8(rotr8(r1));
            t2 = xtime4(t2 ^ r2) ^ r2 ^ rotr8(r2) ^ rotr8(rotr8(r2));
            t3 = xtime4(t3 ^ r3) ^ r3 ^ rotr8(r3) ^ rotr8(rotr8(r3));
        }
        s0 = t0 ^ rk[4u * round];
        s1 = t1 ^ rk[4u * round + 1u];
        s2 = t2 ^ rk[4u * round + 2u];
        s3 = t3 ^ rk[4u * round + 3u];
    }
    store_col(out, s0);
    store_col(out + 4, s1);
    store_col(out + 8, s2);
    store_col(out + 12, s3);
}

/* RFC 4493 2.3: out = in << 1, xor Rb = 0x87 into the last byte when in's top bit was set
 * (no branch on the key-derived bit) */
static void dbl(const uint8_t in[16], uint8_t out[16])
{
    uint8_t carry = (uint8_t)(in[0] >> 7);
    for (unsigned i = 0; i < 15u; i++) {
        out[i] = (uint8_t)((uint8_t)(in[i] << 1) | (uint8_t)(in[i + 1u] >> 7));
    }
    out[15] = (uint8_t)((uint8_t)(in[15] << 1) ^ (uint8_t)(0x87u & (0u - (unsigned)carry)));
}

void jfw_cmac_init(jfw_cmac_t *c, const uint8_t key[JFW_AES128_KEY_BYTES])
{
    uint8_t l[16] = {0};
    jfw_aes128_expand(&c->aes, key);
    jfw_aes128_encrypt(&c->aes, l, l);
    dbl(l, c->k1);
    dbl(c->k1, c->k2);
}

void jfw_cmac(const jfw_cmac_t *c, const uint8_t *msg, size_t len, uint8_t mac[JFW_AES_BLOCK_BYTES])
{
    /* n blocks, the last one complete iff len is a non-zero multiple of 16 (2.4 steps 2-4) */
    size_t n = (len + 15u) / 16u;
    bool complete = n > 0u && len % 16u == 0u;
    if (n == 0u) {
        n = 1u;
    }
    uint8_t x[16] = {0};
    for (size_t b = 0; b + 1u < n; b++) {
        for (unsigned i = 0; i < 16u; i++) {
            x[i] = (uint8_t)(x[i] ^ msg[16u * b + i]);
        }
        jfw_aes128_encrypt(&c->aes, x, x);
    }
    size_t off = 16u * (n - 1u);
    size_t rest = len - off;             /* 1..16 bytes, or 0 for the empty message */
    for (unsigned i = 0; i < 16u; i++) {
        uint8_t m;
        if (i < rest) {
            m = msg[off + i];
        } else if (i == rest) {
            m = 0x80;                    /* padding 10* */
        } else {
            m = 0x00;
        }
        x[i] = (uint8_t)(x[i] ^ m ^ (complete ? c->k1[i] : c->k2[i]));
    }
    jfw_aes128_encrypt(&c->aes, x, mac);
}

bool jfw_ct_equal(const uint8_t *a, const uint8_t *b, size_t n)
{
    uint8_t diff = 0;
    for (size_t i = 0; i < n; i++) {
        diff = (uint8_t)(diff | (a[i] ^ b[i]));
    }
    return diff == 0u;
}
