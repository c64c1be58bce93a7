/* secoc.c - the truncated MAC and the freshness of an authenticated frame, see jfw_secoc.h. */
#include "jfw_secoc.h"

/* data id (2) + the longest CAN FD payload + freshness (4) */
#define AUTH_INPUT_MAX (2u + JFW_SECOC_PAYLOAD_MAX + 4u)

static size_t auth_input(uint8_t *buf, uint16_t data_id, const uint8_t *payload, size_t len, uint32_t freshness)
{
    buf[0] = (uint8_t)(data_id >> 8);
    buf[1] = (uint8_t)data_id;
    for (size_t i = 0; i < len; i++) {
        buf[2u + i] = payload[i];
    }
    for (unsigned i = 0; i < 4u; i++) {
        buf[2u + len + i] = (uint8_t)(freshness >> (24u - 8u * i));
    }
    return 2u + len + 4u;
}

bool jfw_secoc_mac(const jfw_cmac_t *key, uint16_t data_id, const uint8_t *payload, size_t len,
                   uint32_t freshness, uint8_t mac[JFW_SECOC_MAC_BYTES])
{
    if (len > JFW_SECOC_PAYLOAD_MAX) {
        return false;
    }
    uint8_t buf[AUTH_INPUT_MAX];
    uint8_t full[JFW_AES_BLOCK_BYTES];
    jfw_cmac(key, buf, auth_input(buf, data_id, payload, len, freshness), full);
    for (unsigned i = 0; i < JFW_SECOC_MAC_BYTES; i++) {
        mac[i] = full[i];       /* SecOC truncates to the leftmost bits */
    }
    return true;
}

bool jfw_secoc_verify(const jfw_cmac_t *key, uint16_t data_id, const uint8_t *payload, size_t len,
                      uint32_t freshness, const uint8_t mac[JFW_SECOC_MAC_BYTES])
{
    uint8_t expected[JFW_SECOC_MAC_BYTES];
    if (!jfw_secoc_mac(key, data_id, payload, len, freshness, expected)) {
        return false;
    }
    return jfw_ct_equal(expected, mac, JFW_SECOC_MAC_BYTES);
}

uint32_t jfw_secoc_fresh_candidate(const jfw_secoc_fresh_t *f, uint32_t fv_low)
{
    const uint32_t mask = (1u << JFW_SECOC_FV_TX_BITS) - 1u;
    const uint32_t low = fv_low & mask;
    uint32_t c = (f->last & ~mask) | low;
    if (c <= f->last) {
        c += mask + 1u;         /* the low bits wrapped since the last accepted value */
    }
    return c;
}

void jfw_secoc_fresh_accept(jfw_secoc_fresh_t *f, uint32_t candidate)
{
    f->last = candidate;
}
