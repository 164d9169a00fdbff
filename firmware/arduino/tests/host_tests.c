/*
 * Host tests of the sketch's C codec and state machine: every shared vector,
 * a random-stream fuzz, and the failsafe contract, under ASan and UBSan.
 *
 *   host_tests [FUZZ_BYTES]     prints one line per failure, then "N passed, N failed"
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "gw_codec.h"
#include "gw_logic.h"
#include "gw_vectors.h"

static unsigned passed, failed;

#define CHECK(cond, ...)                                                \
    do {                                                                \
        if (cond) {                                                     \
            passed++;                                                   \
        } else {                                                        \
            failed++;                                                   \
            printf("FAIL %s:%d: ", __FILE__, __LINE__);                 \
            printf(__VA_ARGS__);                                        \
            printf("\n");                                               \
        }                                                               \
    } while (0)

static size_t from_hex(const char *hex, uint8_t *out, size_t cap)
{
    size_t n = strlen(hex) / 2;
    if (n > cap) {
        abort();
    }
    for (size_t i = 0; i < n; i++) {
        unsigned v;
        if (sscanf(hex + 2 * i, "%2x", &v) != 1) {
            abort();
        }
        out[i] = (uint8_t)v;
    }
    return n;
}

static void test_crc_check_value(void)
{
    uint8_t data[16];
    size_t n = from_hex(GW_CRC_CHECK_INPUT, data, sizeof data);
    CHECK(gw_crc16(0xFFFFu, data, n) == GW_CRC_CHECK, "CRC of 123456789 is 0x%04x",
          gw_crc16(0xFFFFu, data, n));
}

/* Frames compare by their encoding: union padding carries nothing. */
static int same_frame(const gw_frame_t *a, const gw_frame_t *b)
{
    uint8_t ea[GW_MAX_FRAME], eb[GW_MAX_FRAME];
    size_t na = gw_encode(a, ea, sizeof ea), nb = gw_encode(b, eb, sizeof eb);
    return na && na == nb && memcmp(ea, eb, na) == 0;
}

static void test_valid_vectors(void)
{
    for (size_t v = 0; v < sizeof VALID / sizeof VALID[0]; v++) {
        uint8_t expected[GW_MAX_FRAME], got[GW_MAX_FRAME];
        size_t n = from_hex(VALID[v].hex, expected, sizeof expected);
        size_t m = gw_encode(&VALID[v].frame, got, sizeof got);
        CHECK(m == n && memcmp(got, expected, n) == 0, "encode %s", VALID[v].name);
        CHECK(gw_encode(&VALID[v].frame, got, n - 1) == 0, "encode %s into too small a buffer",
              VALID[v].name);

        gw_decoder_t d;
        gw_decoder_init(&d);
        gw_frame_t frame;
        int frames = 0;
        for (size_t i = 0; i < n; i++) {
            gw_decoder_push(&d, expected[i]);
            while (gw_decoder_next(&d, &frame)) {
                frames++;
                CHECK(frame.type == VALID[v].frame.type && frame.sequence == VALID[v].frame.sequence &&
                          same_frame(&frame, &VALID[v].frame),
                      "decode %s", VALID[v].name);
            }
        }
        CHECK(frames == 1 && d.len == 0 && d.skipped_bytes == 0, "decode %s: %d frames", VALID[v].name,
              frames);
    }
}

static void test_stream_vectors(void)
{
    for (size_t v = 0; v < sizeof STREAMS / sizeof STREAMS[0]; v++) {
        const stream_vector_t *s = &STREAMS[v];
        static uint8_t stream[4096];
        size_t n = from_hex(s->hex, stream, sizeof stream);
        gw_decoder_t d;
        gw_decoder_init(&d);
        unsigned frames = 0;
        int frames_match = 1;
        for (size_t i = 0; i < n; i++) {
            CHECK(gw_decoder_push(&d, stream[i]) == 0, "%s: buffer full at byte %zu", s->name, i);
            gw_frame_t frame;
            while (gw_decoder_next(&d, &frame)) {
                uint8_t got[GW_MAX_FRAME], expected[GW_MAX_FRAME];
                size_t m = gw_encode(&frame, got, sizeof got);
                if (frames >= s->n_frames) {
                    frames_match = 0;
                } else {
                    size_t e = from_hex(s->frames[frames], expected, sizeof expected);
                    frames_match &= m == e && memcmp(got, expected, e) == 0;
                }
                frames++;
            }
        }
        CHECK(frames == s->n_frames && frames_match, "%s: %u frames, expected %u", s->name, frames,
              s->n_frames);
        CHECK(d.crc_errors == s->crc_errors && d.header_errors == s->header_errors &&
                  d.rejected_frames == s->rejected_frames && d.skipped_bytes == s->skipped_bytes &&
                  d.len == s->pending_bytes,
              "%s: counters crc %u header %u rejected %u skipped %lu pending %u", s->name,
              d.crc_errors, d.header_errors, d.rejected_frames, (unsigned long)d.skipped_bytes,
              (unsigned)d.len);
    }
}

static uint32_t rng_state = 0x12345678u;

static uint32_t rng(void)
{
    /* xorshift32: reproducible without the C library's rand() */
    rng_state ^= rng_state << 13;
    rng_state ^= rng_state >> 17;
    rng_state ^= rng_state << 5;
    return rng_state;
}

static gw_frame_t random_frame(void)
{
    gw_frame_t f;
    memset(&f, 0, sizeof f);
    static const uint8_t types[] = {GW_TYPE_MOTOR, GW_TYPE_ARM, GW_TYPE_DISARM, GW_TYPE_LED,
                                    GW_TYPE_PING, GW_TYPE_TELEMETRY, GW_TYPE_ACK};
    f.type = types[rng() % sizeof types];
    f.sequence = (uint8_t)rng();
    for (unsigned i = 0; i < GW_MOTORS; i++) {
        f.u.motor.pulse_us[i] = (uint16_t)(GW_PULSE_MIN_US + rng() % 1001u);
    }
    if (f.type == GW_TYPE_LED) {
        f.u.led.on = (uint8_t)(rng() & 1u);
    } else if (f.type == GW_TYPE_TELEMETRY) {
        uint8_t *raw = (uint8_t *)&f.u.telemetry;
        for (size_t i = 0; i < sizeof f.u.telemetry; i++) {
            raw[i] = (uint8_t)rng();
        }
    } else if (f.type == GW_TYPE_ACK) {
        f.u.ack.acked_type = (uint8_t)rng();
        f.u.ack.acked_sequence = (uint8_t)rng();
        f.u.ack.flags = (uint8_t)rng();
    }
    return f;
}

/*
 * Random garbage, every byte value included, with valid frames planted after
 * 40 zero bytes (enough to complete and fail any candidate the garbage left
 * open): the decoder must never overflow, must hand back every planted frame in
 * order, and must account for every byte.
 */
static void test_fuzz(unsigned long total_bytes)
{
    gw_decoder_t d;
    gw_decoder_init(&d);
    unsigned long bytes = 0, planted = 0, recovered = 0, extra = 0, frame_bytes = 0;
    gw_frame_t expected[64];
    unsigned head = 0, tail = 0;
    int overflow = 0;
    while (bytes < total_bytes) {
        uint8_t chunk[512];
        size_t n = 0;
        unsigned garbage = rng() % 200u;
        for (unsigned i = 0; i < garbage; i++) {
            uint32_t r = rng();
            /* Bias towards the sync bytes so that false candidates are common. */
            static const uint8_t likely[] = {GW_SYNC0, GW_SYNC1, GW_VERSION};
            chunk[n++] = ((r >> 8) & 3u) < 3u ? likely[(r >> 8) & 3u] : (uint8_t)r;
        }
        memset(chunk + n, 0, GW_MAX_FRAME);
        n += GW_MAX_FRAME;
        gw_frame_t f = random_frame();
        size_t m = gw_encode(&f, chunk + n, sizeof chunk - n);
        if (m) {
            expected[head++ % 64] = f;
            planted++;
            n += m;
        }
        for (size_t i = 0; i < n; i++) {
            overflow |= gw_decoder_push(&d, chunk[i]);
            gw_frame_t got;
            while (gw_decoder_next(&d, &got)) {
                uint8_t enc[GW_MAX_FRAME];
                frame_bytes += gw_encode(&got, enc, sizeof enc);
                if (tail != head && same_frame(&got, &expected[tail % 64])) {
                    tail++;
                    recovered++;
                } else {
                    extra++; /* a frame the garbage happened to contain */
                }
            }
        }
        bytes += n;
    }
    CHECK(!overflow, "fuzz: decoder buffer overflowed");
    CHECK(recovered == planted, "fuzz: %lu of %lu planted frames recovered", recovered, planted);
    CHECK(d.rejected_frames != 0 || bytes == d.skipped_bytes + frame_bytes + d.len,
          "fuzz: %lu bytes, %lu skipped + %lu in frames + %u pending", bytes,
          (unsigned long)d.skipped_bytes, frame_bytes, (unsigned)d.len);
    CHECK(d.crc_errors > 0 && d.header_errors > 0, "fuzz: the garbage made no false candidates");
    printf("fuzz: %lu bytes, %lu frames planted and recovered, %lu extra, %u crc / %u header errors\n",
           bytes, planted, extra, d.crc_errors, d.header_errors);
}

static void test_encoder_refuses_invalid_frames(void)
{
    uint8_t out[GW_MAX_FRAME];
    gw_frame_t f;
    memset(&f, 0, sizeof f);
    f.type = GW_TYPE_MOTOR;
    for (unsigned i = 0; i < GW_MOTORS; i++) {
        f.u.motor.pulse_us[i] = 1500;
    }
    f.u.motor.pulse_us[2] = 2001;
    CHECK(gw_encode(&f, out, sizeof out) == 0, "encoder took a 2001 us pulse");
    f.u.motor.pulse_us[2] = 999;
    CHECK(gw_encode(&f, out, sizeof out) == 0, "encoder took a 999 us pulse");
    f.type = GW_TYPE_LED;
    f.u.led.on = 2;
    CHECK(gw_encode(&f, out, sizeof out) == 0, "encoder took LED value 2");
    f.type = 0x06;
    CHECK(gw_encode(&f, out, sizeof out) == 0, "encoder took type 0x06");
}

static gw_frame_t host_frame(uint8_t type, uint8_t sequence, uint16_t pulse_us)
{
    gw_frame_t f;
    memset(&f, 0, sizeof f);
    f.type = type;
    f.sequence = sequence;
    for (unsigned i = 0; i < GW_MOTORS; i++) {
        f.u.motor.pulse_us[i] = pulse_us;
    }
    return f;
}

static int all_outputs(const gw_logic_t *g, uint16_t pulse_us)
{
    for (unsigned i = 0; i < GW_MOTORS; i++) {
        if (g->pulse_us[i] != pulse_us) {
            return 0;
        }
    }
    return 1;
}

static void test_state_machine(void)
{
    gw_logic_t g;
    gw_frame_t ack, f;
    gw_logic_init(&g, 0);
    CHECK(all_outputs(&g, 1000) && g.flags == 0, "power-on: outputs at the minimum, disarmed");

    f = host_frame(GW_TYPE_MOTOR, 0, 1500);
    CHECK(!gw_logic_on_frame(&g, &f, 10, &ack) && all_outputs(&g, 1000), "disarmed: motor frame ignored");

    f = host_frame(GW_TYPE_ARM, 1, 0);
    CHECK(gw_logic_on_frame(&g, &f, 20, &ack) && ack.type == GW_TYPE_ACK &&
              ack.u.ack.acked_type == GW_TYPE_ARM && ack.u.ack.acked_sequence == 1 &&
              ack.u.ack.flags == GW_FLAG_ARMED,
          "arm is acknowledged with the armed flag");
    CHECK(all_outputs(&g, 1000), "armed: outputs stay at the minimum until a motor frame");

    f = host_frame(GW_TYPE_MOTOR, 2, 1600);
    gw_logic_on_frame(&g, &f, 30, &ack);
    CHECK(all_outputs(&g, 1600), "armed: motor frame applied");

    gw_logic_tick(&g, 129);
    CHECK(all_outputs(&g, 1600) && (g.flags & GW_FLAG_ARMED), "99 ms of silence: still armed");
    f = host_frame(GW_TYPE_ARM, 3, 0);
    gw_logic_on_frame(&g, &f, 129, &ack);
    gw_logic_tick(&g, 130);
    CHECK(all_outputs(&g, 1000) && g.flags == GW_FLAG_FAILSAFE,
          "100 ms without a motor frame (an arm does not count): failsafe, disarmed, minimum");

    f = host_frame(GW_TYPE_MOTOR, 4, 1700);
    gw_logic_on_frame(&g, &f, 140, &ack);
    CHECK(all_outputs(&g, 1000) && g.flags == GW_FLAG_FAILSAFE, "failsafe: a fresh motor frame alone is not enough");
    f = host_frame(GW_TYPE_ARM, 5, 0);
    gw_logic_on_frame(&g, &f, 150, &ack);
    CHECK(all_outputs(&g, 1000) && g.flags == GW_FLAG_ARMED, "re-arm clears the flag, outputs still minimum");
    f = host_frame(GW_TYPE_MOTOR, 6, 1700);
    gw_logic_on_frame(&g, &f, 160, &ack);
    CHECK(all_outputs(&g, 1700), "re-armed and a fresh motor frame: applied");

    f = host_frame(GW_TYPE_DISARM, 7, 0);
    gw_logic_on_frame(&g, &f, 170, &ack);
    CHECK(all_outputs(&g, 1000) && g.flags == 0, "disarm: minimum");
    gw_logic_tick(&g, 1000);
    CHECK(g.flags == 0, "disarmed: silence is no failsafe");

    f = host_frame(GW_TYPE_LED, 8, 0);
    f.u.led.on = 1;
    gw_logic_on_frame(&g, &f, 1000, &ack);
    CHECK(g.flags == GW_FLAG_LED && ack.u.ack.acked_type == GW_TYPE_LED, "LED on");

    CHECK(g.dropped_frames == 0, "no sequence gap so far: %u", g.dropped_frames);
    f = host_frame(GW_TYPE_PING, 12, 0);
    gw_logic_on_frame(&g, &f, 1000, &ack);
    CHECK(g.dropped_frames == 3 && g.last_sequence == 12, "sequence 8 to 12: 3 dropped");
    f = host_frame(GW_TYPE_PING, 12, 0);
    gw_logic_on_frame(&g, &f, 1000, &ack);
    CHECK(g.dropped_frames == 3, "a repeated sequence drops nothing");
    f = host_frame(GW_TYPE_PING, 1, 0);
    gw_logic_on_frame(&g, &f, 1000, &ack);
    CHECK(g.dropped_frames == 3 + 244, "the gap wraps at 256: %u", g.dropped_frames);

    gw_logic_init(&g, 1);
    CHECK(g.flags == GW_FLAG_WATCHDOG_RESET, "a watchdog reset is reported");

    /* The failsafe clock wraps with the millisecond counter. */
    gw_logic_init(&g, 0);
    f = host_frame(GW_TYPE_ARM, 0, 0);
    gw_logic_on_frame(&g, &f, 0xFFFFFFF0u, &ack);
    f = host_frame(GW_TYPE_MOTOR, 1, 1200);
    gw_logic_on_frame(&g, &f, 0xFFFFFFF0u, &ack);
    gw_logic_tick(&g, 0x00000050u);
    CHECK(all_outputs(&g, 1200), "96 ms across the clock's wrap: still armed");
    gw_logic_tick(&g, 0x00000054u);
    CHECK(g.flags == GW_FLAG_FAILSAFE, "100 ms across the clock's wrap: failsafe");
}

static void test_battery(void)
{
    CHECK(gw_battery_mv(0) == 0, "0 counts");
    CHECK(gw_battery_mv(1023) == 20000, "full scale: %u mV", gw_battery_mv(1023));
    CHECK(gw_battery_mv(614) == 12004, "614 counts: %u mV", gw_battery_mv(614));
}

int main(int argc, char **argv)
{
    unsigned long fuzz_bytes = argc > 1 ? strtoul(argv[1], NULL, 10) : 2000000ul;
    test_crc_check_value();
    test_valid_vectors();
    test_stream_vectors();
    test_encoder_refuses_invalid_frames();
    test_state_machine();
    test_battery();
    test_fuzz(fuzz_bytes);
    printf("%u passed, %u failed\n", passed, failed);
    return failed ? 1 : 0;
}
