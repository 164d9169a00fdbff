/* gw_logic: see gw_logic.h. */
#include "gw_logic.h"

#include <string.h>

static void outputs_to_minimum(gw_logic_t *g)
{
    for (unsigned i = 0; i < GW_MOTORS; i++) {
        g->pulse_us[i] = GW_PULSE_MIN_US;
    }
}

void gw_logic_init(gw_logic_t *g, uint8_t watchdog_reset)
{
    memset(g, 0, sizeof *g);
    g->flags = watchdog_reset ? GW_FLAG_WATCHDOG_RESET : 0;
    outputs_to_minimum(g);
}

static void count_sequence(gw_logic_t *g, uint8_t sequence)
{
    if (g->have_sequence) {
        uint8_t missing = (uint8_t)(sequence - g->last_sequence - 1u);
        /* A repeated sequence number is a resend, not 255 lost frames. */
        if (sequence != g->last_sequence) {
            g->dropped_frames = (uint16_t)(g->dropped_frames + missing);
        }
    }
    g->have_sequence = 1;
    g->last_sequence = sequence;
}

int gw_logic_on_frame(gw_logic_t *g, const gw_frame_t *frame, uint32_t now_ms, gw_frame_t *ack)
{
    count_sequence(g, frame->sequence);
    switch (frame->type) {
    case GW_TYPE_MOTOR:
        if (g->flags & GW_FLAG_ARMED) {
            memcpy(g->pulse_us, frame->u.motor.pulse_us, sizeof g->pulse_us);
            g->last_motor_ms = now_ms;
        }
        return 0; /* telemetry's last_sequence confirms motor frames */
    case GW_TYPE_ARM:
        if (!(g->flags & GW_FLAG_ARMED)) {
            /* Outputs stay at the minimum until a motor frame after this arm;
             * the failsafe clock starts now, so an arm alone times out too.
             * Arming again while armed does not restart it. */
            g->flags = (uint8_t)((g->flags | GW_FLAG_ARMED) & ~GW_FLAG_FAILSAFE);
            g->last_motor_ms = now_ms;
            outputs_to_minimum(g);
        }
        break;
    case GW_TYPE_DISARM:
        g->flags = (uint8_t)(g->flags & ~GW_FLAG_ARMED);
        outputs_to_minimum(g);
        break;
    case GW_TYPE_LED:
        g->flags = frame->u.led.on ? (uint8_t)(g->flags | GW_FLAG_LED)
                                   : (uint8_t)(g->flags & ~GW_FLAG_LED);
        break;
    case GW_TYPE_PING:
        break;
    default:
        return 0; /* gateway-to-host frames are not for us */
    }
    memset(ack, 0, sizeof *ack);
    ack->type = GW_TYPE_ACK;
    ack->u.ack.acked_type = frame->type;
    ack->u.ack.acked_sequence = frame->sequence;
    ack->u.ack.flags = g->flags;
    return 1;
}

void gw_logic_tick(gw_logic_t *g, uint32_t now_ms)
{
    if ((g->flags & GW_FLAG_ARMED) && (uint32_t)(now_ms - g->last_motor_ms) >= GW_FAILSAFE_TIMEOUT_MS) {
        g->flags = (uint8_t)((g->flags & ~GW_FLAG_ARMED) | GW_FLAG_FAILSAFE);
        outputs_to_minimum(g);
    }
}

uint16_t gw_battery_mv(uint16_t adc)
{
    const uint32_t num = (uint32_t)GW_BATTERY_VREF_MV *
                         (GW_BATTERY_DIVIDER_TOP_OHM + GW_BATTERY_DIVIDER_BOTTOM_OHM) /
                         GW_BATTERY_DIVIDER_BOTTOM_OHM;
    return (uint16_t)(((uint32_t)adc * num + GW_ADC_FULL_SCALE / 2u) / GW_ADC_FULL_SCALE);
}

void gw_logic_telemetry(const gw_logic_t *g, const gw_decoder_t *d, uint32_t now_ms,
                        uint16_t battery_adc, uint16_t rx_overruns, gw_frame_t *out)
{
    memset(out, 0, sizeof *out);
    out->type = GW_TYPE_TELEMETRY;
    gw_telemetry_t *t = &out->u.telemetry;
    t->uptime_ms = now_ms;
    t->battery_adc = battery_adc;
    t->battery_mv = gw_battery_mv(battery_adc);
    t->flags = g->flags;
    t->last_sequence = g->last_sequence;
    t->crc_errors = d->crc_errors;
    t->header_errors = d->header_errors;
    t->rejected_frames = d->rejected_frames;
    t->dropped_frames = g->dropped_frames;
    t->rx_overruns = rx_overruns;
    memcpy(t->pulse_us, g->pulse_us, sizeof t->pulse_us);
}
