#include "wire.h"

#ifdef __AVR__
#include <util/crc16.h>
#endif

uint16_t crc16_update(uint16_t crc, uint8_t byte) {
#ifdef __AVR__
    /* avr-libc's XMODEM update is the unreflected polynomial 0x1021; from 0xFFFF it is
     * CRC-16/IBM-3740. */
    return _crc_xmodem_update(crc, byte);
#else
    crc ^= (uint16_t)byte << 8;
    for (uint8_t i = 0; i < 8; i++) {
        crc = (crc & 0x8000u) ? (uint16_t)((crc << 1) ^ 0x1021u) : (uint16_t)(crc << 1);
    }
    return crc;
#endif
}

uint16_t crc16(const uint8_t *data, uint8_t len) {
    uint16_t crc = 0xFFFFu;
    for (uint8_t i = 0; i < len; i++) {
        crc = crc16_update(crc, data[i]);
    }
    return crc;
}

int8_t body_len(uint8_t type) {
    switch (type) {
    case FT_HELLO: return BODY_HELLO;
    case FT_COMMAND: return BODY_COMMAND;
    case FT_SET_SUPPORT: return BODY_SET_SUPPORT;
    case FT_ENABLE_SERVOS: return BODY_ENABLE_SERVOS;
    case FT_HELLO_ACK: return BODY_HELLO_ACK;
    case FT_SENSOR: return BODY_SENSOR;
    case FT_ACK: return BODY_ACK;
    default: return -1;
    }
}

void decoder_init(struct decoder *d) {
    d->len = 0;
    d->discarding = 0;
}

void decoder_poison(struct decoder *d) {
    d->discarding = 1;
    d->len = 0;
}

/* Decode COBS from in[0..n] (no zero bytes) into out; returns the decoded length or -1. */
static int16_t cobs_decode(const uint8_t *in, uint8_t n, uint8_t *out) {
    uint8_t r = 0;
    uint8_t w = 0;
    while (r < n) {
        uint8_t code = in[r++];
        if (code == 0) {
            return -1;
        }
        uint8_t copy = (uint8_t)(code - 1);
        if ((uint16_t)r + copy > n) {
            return -1;
        }
        for (uint8_t i = 0; i < copy; i++) {
            out[w++] = in[r++];
        }
        if (code != 0xFF && r < n) {
            out[w++] = 0;
        }
    }
    return w;
}

enum push_result decoder_push(struct decoder *d, uint8_t byte, uint8_t *raw, uint8_t *raw_len,
                              enum wire_error *err) {
    if (byte != 0) {
        if (d->discarding) {
            /* Saturating: only "some" matters. */
            if (d->discarding < 0xFF) {
                d->discarding++;
            }
        } else if (d->len < sizeof d->buf) {
            d->buf[d->len++] = byte;
        } else {
            d->discarding = 1;
            d->len = 0;
        }
        return PUSH_NOTHING;
    }
    uint8_t len = d->len;
    uint8_t discarding = d->discarding;
    d->len = 0;
    d->discarding = 0;
    if (discarding) {
        *err = WE_OVERLONG;
        return PUSH_ERROR;
    }
    if (len == 0) {
        return PUSH_NOTHING;
    }
    /* The decoded frame is never longer than the encoded one. */
    int16_t n = cobs_decode(d->buf, len, raw);
    if (n < 0) {
        *err = WE_COBS;
        return PUSH_ERROR;
    }
    if (n < 3) {
        *err = WE_TOO_SHORT;
        return PUSH_ERROR;
    }
    uint8_t m = (uint8_t)(n - 2);
    uint16_t got = get_u16(raw + m);
    if (crc16(raw, m) != got) {
        *err = WE_BAD_CRC;
        return PUSH_ERROR;
    }
    int8_t want = body_len(raw[0]);
    if (want < 0) {
        *err = WE_UNKNOWN_TYPE;
        return PUSH_ERROR;
    }
    if ((uint8_t)want != (uint8_t)(m - 1)) {
        *err = WE_BAD_LENGTH;
        return PUSH_ERROR;
    }
    *raw_len = m;
    return PUSH_FRAME;
}

uint8_t frame_encode(uint8_t *raw, uint8_t len, uint8_t *out) {
    put_u16(raw + len, crc16(raw, len));
    len = (uint8_t)(len + 2);
    /* Every frame is shorter than 254 bytes: one code byte per run of non-zero bytes. */
    uint8_t code_at = 0;
    uint8_t w = 1;
    uint8_t code = 1;
    for (uint8_t i = 0; i < len; i++) {
        if (raw[i] == 0) {
            out[code_at] = code;
            code_at = w++;
            code = 1;
        } else {
            out[w++] = raw[i];
            code++;
        }
    }
    out[code_at] = code;
    out[w++] = 0;
    return w;
}
