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

void jfw_secoc_derive(jfw_cmac_t *out, const jfw_cmac_t *master, const uint8_t label[4], uint32_t value)
{
    uint8_t msg[8];
    uint8_t key[JFW_AES_BLOCK_BYTES];
    for (unsigned i = 0; i < 4u; i++) {
        msg[i] = label[i];
        msg[4u + i] = (uint8_t)(value >> (24u - 8u * i));
    }
    jfw_cmac(master, msg, sizeof msg, key);
    jfw_cmac_init(out, key);
}
