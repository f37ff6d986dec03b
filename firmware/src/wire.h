/* The framing of docs/PROTOCOL.md: COBS, CRC-16/IBM-3740, the frame types and their sizes, and a
 * streaming decoder with a fixed buffer that never overflows. Plain C99, no AVR dependency, so
 * the same file builds for the host. */
#ifndef SLIMDOG_WIRE_H
#define SLIMDOG_WIRE_H

#include <stdint.h>

#define PROTOCOL_VERSION 3u

enum frame_type {
    FT_HELLO = 0x01,
    FT_COMMAND = 0x02,
    FT_SET_SUPPORT = 0x03,
    FT_ENABLE_SERVOS = 0x04,
    FT_HELLO_ACK = 0x81,
    FT_SENSOR = 0x82,
    FT_ACK = 0x83,
};

#define BODY_HELLO 4u
#define BODY_COMMAND 27u
#define BODY_SET_SUPPORT 4u
#define BODY_ENABLE_SERVOS 4u
#define SERVO_MASK_ALL 0x0FFFu /* EnableServos: every channel */
/* seq, version, firmware version, servo count, time, reset cause, 7 fingerprint hashes */
#define BODY_HELLO_ACK 26u
#define BODY_SENSOR 24u
#define BODY_ACK 4u
#define MAX_BODY 27u
/* type + body + crc */
#define MAX_RAW (1u + MAX_BODY + 2u)
/* COBS adds one byte per 254; the delimiter one more: the protocol's MAX_WIRE_LEN (33). */
#define MAX_WIRE (MAX_RAW + 1u + 1u)

#define SENSOR_FLAG_IMU_NEW 0x01u
#define SENSOR_FLAG_GAUGE_NEW 0x02u
#define SENSOR_FLAG_SERVOS_ENABLED 0x04u
#define SENSOR_FLAG_WATCHDOG 0x08u
#define SENSOR_FLAG_PULSE_CLAMPED 0x10u
#define SENSOR_FLAG_IMU_FAULT 0x20u
#define COMMAND_FLAG_LIMP 0x01u
#define NO_SUPPORT_MM 0xFFFFu
#define ACK_OK 0u
#define ACK_REFUSED 1u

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
