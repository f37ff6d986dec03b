/* The framing of docs/PROTOCOL.md: COBS, CRC-16/IBM-3740, the frame types and their sizes, and a
 * streaming decoder with a fixed buffer that never overflows. Plain C99, no AVR dependency, so
 * the same file builds for the host. */
#ifndef SLIMDOG_WIRE_H
#define SLIMDOG_WIRE_H

#include <stdint.h>

/* The protocol version, the frame types (enum frame_type) and their body lengths (BODY_*), the
 * largest frame (MAX_BODY, MAX_RAW, MAX_WIRE), the flags and the codes are generated from
 * slimdog_protocol::wire into the build's config.h (sim-avr/src/firmware.rs, wire_section). */
#include "config.h"

/* Why a frame was dropped (the order of the checks of PROTOCOL.md). */
enum wire_error {
    WE_NONE = 0,
    WE_OVERLONG,
    WE_COBS,
    WE_TOO_SHORT,
    WE_BAD_CRC,
    WE_UNKNOWN_TYPE,
    WE_BAD_LENGTH,
};

/* The receiver: the largest encoded frame's bytes before the delimiter; what does not fit is
 * discarded up to the next delimiter. */
struct decoder {
    uint8_t buf[MAX_WIRE];
    uint8_t len;
    uint8_t discarding;
};

/* Result of feeding one byte. */
enum push_result { PUSH_NOTHING = 0, PUSH_FRAME = 1, PUSH_ERROR = 2 };

uint16_t crc16_update(uint16_t crc, uint8_t byte);
uint16_t crc16(const uint8_t *data, uint8_t len);

void decoder_init(struct decoder *d);
/* Forget the partial frame so that it is counted as bad at its delimiter (a byte was lost). */
void decoder_poison(struct decoder *d);
/* Feed one byte. On PUSH_FRAME, raw[0..*raw_len] is `type || body` (CRC checked and removed);
 * on PUSH_ERROR, *err says why. */
enum push_result decoder_push(struct decoder *d, uint8_t byte, uint8_t *raw, uint8_t *raw_len,
                              enum wire_error *err);

/* The body length of a known type, or -1. */
int8_t body_len(uint8_t type);

/* COBS-encode `type || body` with its CRC and the delimiter into out (MAX_WIRE bytes); returns
 * the bytes written. raw holds type and body; len is 1 + body length; raw must have room for 2
 * more bytes (the CRC). */
uint8_t frame_encode(uint8_t *raw, uint8_t len, uint8_t *out);

static inline void put_u16(uint8_t *p, uint16_t v) {
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
}
static inline void put_u32(uint8_t *p, uint32_t v) {
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
    p[2] = (uint8_t)(v >> 16);
    p[3] = (uint8_t)(v >> 24);
}
static inline uint16_t get_u16(const uint8_t *p) { return (uint16_t)(p[0] | ((uint16_t)p[1] << 8)); }

#endif
