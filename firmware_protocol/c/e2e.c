/**
 * @file e2e.c
 * @brief AUTOSAR E2E Profile 11 (DataIDMode BOTH) for the walker CAN protocol.
 */
#include "e2e.h"

#define CRC8_POLY (0x1Du)
#define CRC8_INIT (0xFFu)
#define CRC8_XOROUT (0xFFu)

uint8_t walker_crc8_update(uint8_t crc, const uint8_t *data, size_t len)
{
    size_t i;
    unsigned bit;

    for (i = 0u; i < len; i++) {
        crc = (uint8_t)(crc ^ data[i]);
        for (bit = 0u; bit < 8u; bit++) {
            crc = (uint8_t)((crc & 0x80u) ? (((unsigned)crc << 1) ^ CRC8_POLY)
                                           : ((unsigned)crc << 1));
        }
    }
    return crc;
}

uint8_t walker_crc8_sae_j1850(const uint8_t *data, size_t len)
{
    return (uint8_t)(walker_crc8_update(CRC8_INIT, data, len) ^ CRC8_XOROUT);
}

uint8_t walker_e2e_p11_crc(const uint8_t *data, size_t len, uint16_t data_id)
{
    uint8_t id[2];
    uint8_t crc;

    id[0] = (uint8_t)(data_id & 0xFFu);
    id[1] = (uint8_t)(data_id >> 8);
    /* AUTOSAR: Crc_CalculateCRC8(.., 0xFF, FALSE) chained, then ^ 0xFF; i.e. the
     * register starts at 0x00 and there is no final xor. */
    crc = walker_crc8_update(0x00u, id, 2u);
    return walker_crc8_update(crc, &data[1], len - 1u);
}

void walker_e2e_p11_protect(uint8_t *data, size_t len, uint16_t data_id, uint8_t counter)
{
    data[1] = (uint8_t)((data[1] & 0xF0u) | (counter & 0x0Fu));
    data[0] = walker_e2e_p11_crc(data, len, data_id);
}

uint8_t walker_e2e_next_counter(uint8_t counter)
{
    return (uint8_t)((counter + 1u) % WALKER_E2E_COUNTER_MODULUS);
}

walker_e2e_status_t walker_e2e_p11_verify(const uint8_t *data,
                                          size_t len,
                                          size_t expected_len,
                                          uint16_t data_id,
                                          uint8_t *counter)
{
    uint8_t ctr;

    if ((len != expected_len) || (len < 2u)) {
        return WALKER_E2E_WRONG_LENGTH;
    }
    if (walker_e2e_p11_crc(data, len, data_id) != data[0]) {
        return WALKER_E2E_CRC_ERROR;
    }
    ctr = (uint8_t)(data[1] & 0x0Fu);
    if (ctr > WALKER_E2E_MAX_COUNTER) {
        return WALKER_E2E_BAD_COUNTER;
    }
    if (counter != NULL) {
        *counter = ctr;
    }
    return WALKER_E2E_OK;
}

walker_e2e_status_t walker_e2e_p11_sequence(walker_e2e_rx_state_t *state,
                                            uint8_t counter,
                                            uint8_t *lost)
{
    uint8_t delta;
    uint8_t synced = state->synced;

    delta = (uint8_t)((counter + WALKER_E2E_COUNTER_MODULUS - state->last_counter)
                      % WALKER_E2E_COUNTER_MODULUS);
    state->last_counter = counter;
    state->synced = 1u;
    *lost = 0u;
    if (synced == 0u) {
        return WALKER_E2E_OK;
    }
    if (delta == 0u) {
        return WALKER_E2E_REPEATED;
    }
    if (delta > 1u) {
        *lost = (uint8_t)(delta - 1u);
        return WALKER_E2E_SKIPPED;
    }
    return WALKER_E2E_OK;
}
