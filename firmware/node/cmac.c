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

/* FIPS 197 4.2.1: multiplication by x in GF(2^8), without a branch on the (secret) top bit */
static uint8_t xtime(uint8_t b)
{
    return (uint8_t)((uint8_t)(b << 1) ^ (uint8_t)(0x1Bu & (0u - (unsigned)(b >> 7))));
}

void jfw_aes128_expand(jfw_aes128_t *aes, const uint8_t key[JFW_AES128_KEY_BYTES])
{
    uint8_t *w = aes->rk;
    for (unsigned i = 0; i < 16u; i++) {
        w[i] = key[i];
    }
    uint8_t rcon = 0x01;
    for (unsigned i = 16; i < JFW_AES128_ROUND_KEY_BYTES; i += 4u) {
        uint8_t t0 = w[i - 4u], t1 = w[i - 3u], t2 = w[i - 2u], t3 = w[i - 1u];
        if (i % 16u == 0u) {            /* RotWord, SubWord, Rcon (5.2) */
            uint8_t r = t0;
            t0 = (uint8_t)(SBOX[t1] ^ rcon);
            t1 = SBOX[t2];
            t2 = SBOX[t3];
            t3 = SBOX[r];
            rcon = xtime(rcon);
        }
        w[i] = (uint8_t)(w[i - 16u] ^ t0);
        w[i + 1u] = (uint8_t)(w[i - 15u] ^ t1);
        w[i + 2u] = (uint8_t)(w[i - 14u] ^ t2);
        w[i + 3u] = (uint8_t)(w[i - 13u] ^ t3);
    }
}

static void add_round_key(uint8_t s[16], const uint8_t *rk)
{
    for (unsigned i = 0; i < 16u; i++) {
        s[i] = (uint8_t)(s[i] ^ rk[i]);
    }
}

/* SubBytes and ShiftRows (5.1.1, 5.1.2) together; the state is column-major, s[r + 4c] */
static void sub_shift(uint8_t s[16])
{
    uint8_t t[16];
    for (unsigned c = 0; c < 4u; c++) {
        for (unsigned r = 0; r < 4u; r++) {
            t[r + 4u * c] = SBOX[s[r + 4u * ((c + r) % 4u)]];
        }
    }
    for (unsigned i = 0; i < 16u; i++) {
        s[i] = t[i];
    }
}

/* MixColumns (5.1.3) */
static void mix_columns(uint8_t s[16])
{
    for (unsigned c = 0; c < 4u; c++) {
        uint8_t *col = &s[4u * c];
        uint8_t a0 = col[0], a1 = col[1], a2 = col[2], a3 = col[3];
        uint8_t all = (uint8_t)(a0 ^ a1 ^ a2 ^ a3);
        col[0] = (uint8_t)(a0 ^ all ^ xtime((uint8_t)(a0 ^ a1)));
        col[1] = (uint8_t)(a1 ^ all ^ xtime((uint8_t)(a1 ^ a2)));
        col[2] = (uint8_t)(a2 ^ all ^ xtime((uint8_t)(a2 ^ a3)));
        col[3] = (uint8_t)(a3 ^ all ^ xtime((uint8_t)(a3 ^ a0)));
    }
}

void jfw_aes128_encrypt(const jfw_aes128_t *aes, const uint8_t in[JFW_AES_BLOCK_BYTES],
                        uint8_t out[JFW_AES_BLOCK_BYTES])
{
    uint8_t s[16];
    for (unsigned i = 0; i < 16u; i++) {
        s[i] = in[i];
    }
    add_round_key(s, aes->rk);
    for (unsigned round = 1; round < 10u; round++) {
        sub_shift(s);
        mix_columns(s);
        add_round_key(s, aes->rk + 16u * round);
    }
    sub_shift(s);
    add_round_key(s, aes->rk + 160);
    for (unsigned i = 0; i < 16u; i++) {
        out[i] = s[i];
    }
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
