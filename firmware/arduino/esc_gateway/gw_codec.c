/* gw_codec: see gw_codec.h and protocols/esc_gateway.md. */
#include "gw_codec.h"

#include <string.h>

uint16_t gw_crc16(uint16_t crc, const uint8_t *data, size_t len)
{
    /* Bitwise: 8 shifts a byte cost less flash than a 512-byte table and are
     * fast enough for 115200 baud on a 16 MHz AVR. */
    for (size_t i = 0; i < len; i++) {
        crc ^= (uint16_t)((uint16_t)data[i] << 8);
        for (uint8_t bit = 0; bit < 8; bit++) {
            crc = (crc & 0x8000u) ? (uint16_t)((crc << 1) ^ 0x1021u) : (uint16_t)(crc << 1);
        }
    }
    return crc;
}

static void put_u16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)(v & 0xFFu);
    p[1] = (uint8_t)(v >> 8);
}

static void put_u32(uint8_t *p, uint32_t v)
{
    put_u16(p, (uint16_t)(v & 0xFFFFu));
    put_u16(p + 2, (uint16_t)(v >> 16));
}

static uint16_t get_u16(const uint8_t *p)
{
    return (uint16_t)(p[0] | ((uint16_t)p[1] << 8));
}

static uint32_t get_u32(const uint8_t *p)
{
    return (uint32_t)get_u16(p) | ((uint32_t)get_u16(p + 2) << 16);
}

static int pulse_in_range(uint16_t pulse_us)
{
    return pulse_us >= GW_PULSE_MIN_US && pulse_us <= GW_PULSE_MAX_US;
}

/* Writes the payload of frame into p; returns its length or -1 if invalid. */
static int encode_payload(const gw_frame_t *f, uint8_t *p)
{
    switch (f->type) {
    case GW_TYPE_MOTOR:
        for (unsigned i = 0; i < GW_MOTORS; i++) {
            if (!pulse_in_range(f->u.motor.pulse_us[i])) {
                return -1;
            }
            put_u16(p + 2 * i, f->u.motor.pulse_us[i]);
        }
        return (int)GW_MOTOR_PAYLOAD_LEN;
    case GW_TYPE_ARM:
    case GW_TYPE_DISARM:
    case GW_TYPE_PING:
        return 0;
    case GW_TYPE_LED:
        if (f->u.led.on > 1) {
            return -1;
        }
        p[0] = f->u.led.on;
        return (int)GW_LED_PAYLOAD_LEN;
    case GW_TYPE_TELEMETRY: {
        const gw_telemetry_t *t = &f->u.telemetry;
        put_u32(p, t->uptime_ms);
        put_u16(p + 4, t->battery_mv);
        put_u16(p + 6, t->battery_adc);
        p[8] = t->flags;
        p[9] = t->last_sequence;
        put_u16(p + 10, t->crc_errors);
        put_u16(p + 12, t->header_errors);
        put_u16(p + 14, t->rejected_frames);
        put_u16(p + 16, t->dropped_frames);
        put_u16(p + 18, t->rx_overruns);
        for (unsigned i = 0; i < GW_MOTORS; i++) {
            put_u16(p + 20 + 2 * i, t->pulse_us[i]);
        }
        return (int)GW_TELEMETRY_PAYLOAD_LEN;
    }
    case GW_TYPE_ACK:
        p[0] = f->u.ack.acked_type;
        p[1] = f->u.ack.acked_sequence;
        p[2] = f->u.ack.flags;
        return (int)GW_ACK_PAYLOAD_LEN;
    default:
        return -1;
    }
}

size_t gw_encode(const gw_frame_t *frame, uint8_t *out, size_t cap)
{
    uint8_t payload[GW_MAX_PAYLOAD];
    int len = encode_payload(frame, payload);
    if (len < 0 || cap < GW_HEADER_LEN + (size_t)len + GW_CRC_LEN) {
        return 0;
    }
    out[0] = GW_SYNC0;
    out[1] = GW_SYNC1;
    out[2] = GW_VERSION;
    out[3] = frame->type;
    out[4] = frame->sequence;
    out[5] = (uint8_t)len;
    memcpy(out + GW_HEADER_LEN, payload, (size_t)len);
    size_t body = GW_HEADER_LEN + (size_t)len;
    put_u16(out + body, gw_crc16(0xFFFFu, out + 2, body - 2));
    return body + GW_CRC_LEN;
}

int gw_parse_payload(uint8_t type, uint8_t sequence, const uint8_t *p, uint8_t len,
                     gw_frame_t *out)
{
    gw_frame_t f;
    memset(&f, 0, sizeof f);
    f.type = type;
    f.sequence = sequence;
    switch (type) {
    case GW_TYPE_MOTOR:
        if (len != GW_MOTOR_PAYLOAD_LEN) {
            return 0;
        }
        for (unsigned i = 0; i < GW_MOTORS; i++) {
            f.u.motor.pulse_us[i] = get_u16(p + 2 * i);
            if (!pulse_in_range(f.u.motor.pulse_us[i])) {
                return 0;
            }
        }
        break;
    case GW_TYPE_ARM:
    case GW_TYPE_DISARM:
    case GW_TYPE_PING:
        if (len != 0) {
            return 0;
        }
        break;
    case GW_TYPE_LED:
        if (len != GW_LED_PAYLOAD_LEN || p[0] > 1) {
            return 0;
        }
        f.u.led.on = p[0];
        break;
    case GW_TYPE_TELEMETRY: {
        if (len != GW_TELEMETRY_PAYLOAD_LEN) {
            return 0;
        }
        gw_telemetry_t *t = &f.u.telemetry;
        t->uptime_ms = get_u32(p);
        t->battery_mv = get_u16(p + 4);
        t->battery_adc = get_u16(p + 6);
        t->flags = p[8];
        t->last_sequence = p[9];
        t->crc_errors = get_u16(p + 10);
        t->header_errors = get_u16(p + 12);
        t->rejected_frames = get_u16(p + 14);
        t->dropped_frames = get_u16(p + 16);
        t->rx_overruns = get_u16(p + 18);
        for (unsigned i = 0; i < GW_MOTORS; i++) {
            t->pulse_us[i] = get_u16(p + 20 + 2 * i);
        }
        break;
    }
    case GW_TYPE_ACK:
        if (len != GW_ACK_PAYLOAD_LEN) {
            return 0;
        }
        f.u.ack.acked_type = p[0];
        f.u.ack.acked_sequence = p[1];
        f.u.ack.flags = p[2];
        break;
    default:
        return 0;
    }
    *out = f;
    return 1;
}

void gw_decoder_init(gw_decoder_t *d)
{
    memset(d, 0, sizeof *d);
}

int gw_decoder_push(gw_decoder_t *d, uint8_t byte)
{
    if (d->len >= sizeof d->buf) {
        return -1;
    }
    d->buf[d->len++] = byte;
    return 0;
}

static void drop(gw_decoder_t *d, uint8_t n)
{
    memmove(d->buf, d->buf + n, (size_t)(d->len - n));
    d->len = (uint8_t)(d->len - n);
}

/* A failed candidate gives up only its first byte: a real frame may start
 * anywhere after it, inside the bytes already buffered. */
static void skip_one(gw_decoder_t *d)
{
    drop(d, 1);
    d->skipped_bytes++;
}

int gw_decoder_next(gw_decoder_t *d, gw_frame_t *out)
{
    for (;;) {
        if (d->len < 1) {
            return 0;
        }
        if (d->buf[0] != GW_SYNC0) {
            skip_one(d);
            continue;
        }
        if (d->len < 2) {
            return 0;
        }
        if (d->buf[1] != GW_SYNC1) {
            skip_one(d);
            continue;
        }
        if (d->len < 3) {
            return 0;
        }
        if (d->buf[2] != GW_VERSION) {
            d->header_errors++;
            skip_one(d);
            continue;
        }
        if (d->len < GW_HEADER_LEN) {
            return 0;
        }
        uint8_t plen = d->buf[5];
        if (plen > GW_MAX_PAYLOAD) {
            d->header_errors++;
            skip_one(d);
            continue;
        }
        uint8_t total = (uint8_t)(GW_HEADER_LEN + plen + GW_CRC_LEN);
        if (d->len < total) {
            return 0;
        }
        uint16_t crc = gw_crc16(0xFFFFu, d->buf + 2, (size_t)(GW_HEADER_LEN - 2 + plen));
        if (crc != get_u16(d->buf + GW_HEADER_LEN + plen)) {
            d->crc_errors++;
            skip_one(d);
            continue;
        }
        int ok = gw_parse_payload(d->buf[3], d->buf[4], d->buf + GW_HEADER_LEN, plen, out);
        drop(d, total);
        if (ok) {
            return 1;
        }
        d->rejected_frames++;
    }
}
