/*
 * gw_codec: the ESC gateway wire format (protocols/esc_gateway.md), in plain C99.
 *
 * Pure: no globals, no I/O, no allocation. The same file builds for the
 * ATmega2560 and for the host, where the shared vectors and a random-stream
 * fuzz test run against it under the address and undefined-behaviour sanitizers.
 */
#ifndef GW_CODEC_H
#define GW_CODEC_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define GW_SYNC0 0xA5u
#define GW_SYNC1 0x5Au
#define GW_VERSION 1u
#define GW_HEADER_LEN 6u   /* sync0 sync1 version type sequence length */
#define GW_CRC_LEN 2u
#define GW_MAX_PAYLOAD 32u
#define GW_MAX_FRAME (GW_HEADER_LEN + GW_MAX_PAYLOAD + GW_CRC_LEN)

#define GW_MOTORS 4u
#define GW_PULSE_MIN_US 1000u
#define GW_PULSE_MAX_US 2000u

/* Frame types: host to gateway below 0x80, gateway to host from 0x80. */
enum {
    GW_TYPE_MOTOR = 0x01,
    GW_TYPE_ARM = 0x02,
    GW_TYPE_DISARM = 0x03,
    GW_TYPE_LED = 0x04,
    GW_TYPE_PING = 0x05,
    GW_TYPE_TELEMETRY = 0x81,
    GW_TYPE_ACK = 0x82
};

/* Status flags, in telemetry and acknowledgements. */
enum {
    GW_FLAG_ARMED = 0x01,
    GW_FLAG_FAILSAFE = 0x02,
    GW_FLAG_LED = 0x04,
    GW_FLAG_WATCHDOG_RESET = 0x08
};

#define GW_MOTOR_PAYLOAD_LEN 8u
#define GW_LED_PAYLOAD_LEN 1u
#define GW_TELEMETRY_PAYLOAD_LEN 28u
#define GW_ACK_PAYLOAD_LEN 3u

typedef struct {
    uint16_t pulse_us[GW_MOTORS]; /* [us] 1000..2000 */
} gw_motor_t;

typedef struct {
    uint8_t on; /* 0 off, 1 on */
} gw_led_t;

typedef struct {
    uint32_t uptime_ms;       /* [ms] since reset, wraps at 2^32 */
    uint16_t battery_mv;      /* [mV] from battery_adc through the divider */
    uint16_t battery_adc;     /* [counts] 0..1023, 10-bit ADC against AVcc */
    uint8_t flags;            /* GW_FLAG_* */
    uint8_t last_sequence;    /* sequence of the last valid host frame */
    uint16_t crc_errors;      /* wrapping counters since reset */
    uint16_t header_errors;
    uint16_t rejected_frames;
    uint16_t dropped_frames;
    uint16_t rx_overruns;
    uint16_t pulse_us[GW_MOTORS]; /* [us] the pulse each output is driving now */
} gw_telemetry_t;

typedef struct {
    uint8_t acked_type;
    uint8_t acked_sequence;
    uint8_t flags; /* GW_FLAG_* after the frame took effect */
} gw_ack_t;

typedef struct {
    uint8_t type;
    uint8_t sequence;
    union {
        gw_motor_t motor;
        gw_led_t led;
        gw_telemetry_t telemetry;
        gw_ack_t ack;
    } u;
} gw_frame_t;

/* CRC-16/CCITT-FALSE (poly 0x1021, no reflection, no final xor); start a frame with 0xFFFF. */
uint16_t gw_crc16(uint16_t crc, const uint8_t *data, size_t len);

/* Encode frame into out; returns the frame's length, or 0 when the frame is
 * invalid (unknown type, value out of range) or cap is too small. */
size_t gw_encode(const gw_frame_t *frame, uint8_t *out, size_t cap);

/* Check and parse a payload; returns 1 and fills out, or 0 when the payload
 * is rejected (unknown type, wrong length for the type, value out of range). */
int gw_parse_payload(uint8_t type, uint8_t sequence, const uint8_t *payload, uint8_t len,
                     gw_frame_t *out);

/* Incremental stream decoder with resynchronisation. */
typedef struct {
    uint8_t buf[GW_MAX_FRAME];
    uint8_t len;
    uint16_t crc_errors;      /* candidates whose CRC did not match */
    uint16_t header_errors;   /* candidates with a bad version or length */
    uint16_t rejected_frames; /* CRC-valid frames with a payload gw_parse_payload refused */
    uint32_t skipped_bytes;   /* bytes not part of any CRC-valid frame */
} gw_decoder_t;

void gw_decoder_init(gw_decoder_t *d);

/* Append one received byte. Returns 0, or -1 when the buffer was full (cannot
 * happen if gw_decoder_next is called until it returns 0 after every push). */
int gw_decoder_push(gw_decoder_t *d, uint8_t byte);

/* Take the next decoded frame out of the buffer: 1 and *out filled, or 0 when
 * more bytes are needed. Call until it returns 0 after each push. */
int gw_decoder_next(gw_decoder_t *d, gw_frame_t *out);

#ifdef __cplusplus
}
#endif

#endif
