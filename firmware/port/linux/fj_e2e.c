#include "fj_e2e.h"

static uint8_t crc8_update(uint8_t crc, uint8_t byte)
{
    crc = (uint8_t)(crc ^ byte);
    for (int i = 0; i < 8; i++) {
        crc = (crc & 0x80u) ? (uint8_t)((uint8_t)(crc << 1) ^ 0x1Du) : (uint8_t)(crc << 1);
    }
    return crc;
}

uint8_t fj_crc8_j1850(const uint8_t *data, size_t len)
{
    uint8_t crc = 0xFFu;
    for (size_t i = 0; i < len; i++) {
        crc = crc8_update(crc, data[i]);
    }
    return (uint8_t)(crc ^ 0xFFu);
}

uint8_t fj_e2e_crc(uint32_t can_id, const uint8_t *data, size_t len)
{
    uint8_t crc = 0xFFu;
    crc = crc8_update(crc, (uint8_t)(can_id & 0xFFu));
    crc = crc8_update(crc, (uint8_t)((can_id >> 8) & 0xFFu));
    for (size_t i = 1; i < len; i++) {
        crc = crc8_update(crc, data[i]);
    }
    return (uint8_t)(crc ^ 0xFFu);
}

uint8_t fj_e2e_next_counter(uint8_t c)
{
    return c >= FJ_E2E_COUNTER_MAX ? 0u : (uint8_t)(c + 1u);
}
