/**
 * @file e2e.h
 * @brief AUTOSAR E2E Profile 11 (DataIDMode BOTH) for the walker CAN protocol.
 *
 * Hand-written companion of the cantools-generated walker.h / walker.c. Frame layout
 * (see docs/protocol.md): byte 0 = CRC with the SAE-J1850 polynomial 0x1D over
 * (DataID low byte, DataID high byte, data bytes 1..n-1), register starting at 0x00,
 * no final xor (AUTOSAR's chained Crc_CalculateCRC8 calls);
 * byte 1 bits 0..3 = alive counter 0..14 (15 is invalid). DataIDs, periods and
 * timeouts come from walker_protocol.h, generated from walker.dbc.
 *
 * Receiving a protected frame, in the order the Python receiver uses:
 *   1. walker_e2e_p11_verify()   length, CRC, counter value;
 *   2. walker_<msg>_unpack() and walker_<msg>_<signal>_is_in_range() for each signal;
 *   3. walker_e2e_p11_sequence() alive counter against the last accepted frame.
 */
#ifndef WALKER_E2E_H
#define WALKER_E2E_H

#ifdef __cplusplus
extern "C" {
#endif

#include <stddef.h>
#include <stdint.h>

#define WALKER_E2E_COUNTER_MODULUS (15u)
#define WALKER_E2E_MAX_COUNTER (14u)

/** Classification of a received frame (same meaning as the Python FrameStatus). */
typedef enum {
    WALKER_E2E_OK = 0,        /**< counter advanced by one, or first frame */
    WALKER_E2E_SKIPPED,       /**< counter advanced by more than one: frames lost */
    WALKER_E2E_REPEATED,      /**< same counter as the last accepted frame: stale */
    WALKER_E2E_CRC_ERROR,     /**< CRC mismatch */
    WALKER_E2E_WRONG_LENGTH,  /**< data length differs from the DBC */
    WALKER_E2E_BAD_COUNTER    /**< counter value 15 (out of range) */
} walker_e2e_status_t;

/** Receiver state of one message. Zero-initialise before the first frame. */
typedef struct {
    uint8_t last_counter;
    uint8_t synced; /**< 0 until a frame has been accepted */
} walker_e2e_rx_state_t;

/** CRC-8/SAE-J1850 register update (no final xor). */
uint8_t walker_crc8_update(uint8_t crc, const uint8_t *data, size_t len);

/** CRC-8/SAE-J1850 of data: init 0xFF, xorout 0xFF (check: "123456789" -> 0x4B). */
uint8_t walker_crc8_sae_j1850(const uint8_t *data, size_t len);

/** Profile 11 CRC of a frame of len >= 2 bytes (byte 0, the CRC itself, skipped). */
uint8_t walker_e2e_p11_crc(const uint8_t *data, size_t len, uint16_t data_id);

/** Write the counter (0..14, masked) and the CRC into a frame of len >= 2 bytes. */
void walker_e2e_p11_protect(uint8_t *data, size_t len, uint16_t data_id, uint8_t counter);

/** The alive counter following counter (14 -> 0). */
uint8_t walker_e2e_next_counter(uint8_t counter);

/**
 * Check length, CRC and counter value of a received frame. Returns WALKER_E2E_OK,
 * WALKER_E2E_WRONG_LENGTH, WALKER_E2E_CRC_ERROR or WALKER_E2E_BAD_COUNTER; on OK
 * *counter (if not NULL) receives the alive counter. Does not touch any state.
 */
walker_e2e_status_t walker_e2e_p11_verify(const uint8_t *data,
                                          size_t len,
                                          size_t expected_len,
                                          uint16_t data_id,
                                          uint8_t *counter);

/**
 * Compare a verified, in-range frame's counter with the last accepted one and
 * accept it. Returns OK, SKIPPED (*lost = frames lost) or REPEATED.
 */
walker_e2e_status_t walker_e2e_p11_sequence(walker_e2e_rx_state_t *state,
                                            uint8_t counter,
                                            uint8_t *lost);

#ifdef __cplusplus
}
#endif

#endif /* WALKER_E2E_H */
