/*
 * gw_logic: the gateway's state machine (protocols/esc_gateway.md, "Gateway
 * state machine"), pure C99 so the host compiler tests it.
 *
 * The sketch feeds it decoded frames and a millisecond clock and copies
 * pulse_us to the timers; it never decides anything about safety itself.
 */
#ifndef GW_LOGIC_H
#define GW_LOGIC_H

#include <stdint.h>

#include "gw_codec.h"

#ifdef __cplusplus
extern "C" {
#endif

/* No valid motor frame for this long while armed: every output to the minimum. */
#define GW_FAILSAFE_TIMEOUT_MS 100u
/* Telemetry period: 20 Hz. */
#define GW_TELEMETRY_PERIOD_MS 50u

typedef struct {
    uint8_t flags;             /* GW_FLAG_* */
    uint8_t have_sequence;     /* a valid host frame has arrived since reset */
    uint8_t last_sequence;
    uint16_t dropped_frames;   /* host frames missing from the sequence, wrapping */
    uint32_t last_motor_ms;    /* last valid motor frame, or the arm that started the timer */
    uint16_t pulse_us[GW_MOTORS]; /* [us] what the outputs must drive now */
} gw_logic_t;

/* Battery divider on A0: top resistor from the battery to the pin, bottom
 * from the pin to ground; the ADC measures against AVcc. */
#ifndef GW_BATTERY_VREF_MV
#define GW_BATTERY_VREF_MV 5000u
#endif
#ifndef GW_BATTERY_DIVIDER_TOP_OHM
#define GW_BATTERY_DIVIDER_TOP_OHM 15000u
#endif
#ifndef GW_BATTERY_DIVIDER_BOTTOM_OHM
#define GW_BATTERY_DIVIDER_BOTTOM_OHM 5000u
#endif
#define GW_ADC_FULL_SCALE 1023u

/* Battery voltage [mV] for a 10-bit reading [counts], rounded to nearest. */
uint16_t gw_battery_mv(uint16_t adc);

/* Power-on: disarmed, every output at the minimum. watchdog_reset: the reset
 * cause register said the watchdog reset the MCU. */
void gw_logic_init(gw_logic_t *g, uint8_t watchdog_reset);

/* Take one valid host frame received at now_ms. Returns 1 when *ack holds an
 * acknowledgement to send (sequence left for the caller to fill). */
int gw_logic_on_frame(gw_logic_t *g, const gw_frame_t *frame, uint32_t now_ms, gw_frame_t *ack);

/* Advance the clock; trips the failsafe when a motor frame is overdue. */
void gw_logic_tick(gw_logic_t *g, uint32_t now_ms);

/* Fill *out with the telemetry frame for now (sequence left for the caller). */
void gw_logic_telemetry(const gw_logic_t *g, const gw_decoder_t *d, uint32_t now_ms,
                        uint16_t battery_adc, uint16_t rx_overruns, gw_frame_t *out);

#ifdef __cplusplus
}
#endif

#endif
