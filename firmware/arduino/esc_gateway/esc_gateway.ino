/*
 * esc_gateway: fcd's ESC gateway for the Arduino Mega 2560 / Mega ADK (ATmega2560, 16 MHz).
 *
 * Takes frames from the host over USB serial (UART0, 115200 8N1) and drives four
 * ESC outputs from hardware timers; reports battery voltage and status at 20 Hz.
 * Wire format and contract: protocols/esc_gateway.md. The decisions live in the
 * plain C files beside this one (gw_codec, gw_logic); this file only moves bytes
 * and registers, using avr-libc alone so that it builds with or without the
 * Arduino core.
 *
 * Outputs (all off the external-interrupt pins D2, D3, D18-D21):
 *   M1 D6  PH3 OC4A    M2 D7  PH4 OC4B    M3 D8  PH5 OC4C    M4 D5  PE3 OC3A
 * Port B (the LED's) carries no output: simavr lets a PORTB write override a
 * compare-output pin, which the real chip does not.
 * LED D13 (PB7), battery divider on A0 (PF0/ADC0).
 */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/wdt.h>
#include <stdint.h>

#include "gw_codec.h"
#include "gw_logic.h"

#ifndef F_CPU
#define F_CPU 16000000UL
#endif

/* ESC pulse rate [Hz], 50..490: the period must stay longer than the 2000 us maximum pulse. */
#ifndef ESC_PULSE_RATE_HZ
#define ESC_PULSE_RATE_HZ 490
#endif
#if ESC_PULSE_RATE_HZ < 50 || ESC_PULSE_RATE_HZ > 490
#error "ESC_PULSE_RATE_HZ must be within 50..490"
#endif

#define UART_BAUD 115200UL
#define PWM_TICKS_PER_US 2u /* timer clock F_CPU / 8 = 2 MHz */
#define PWM_TOP ((uint16_t)(F_CPU / 8UL / ESC_PULSE_RATE_HZ - 1UL))

/* The reset cause, read before anything else runs (avr-libc's recommended way:
 * a watchdog reset leaves the watchdog running at its shortest period). */
static uint8_t reset_cause __attribute__((section(".noinit")));
extern "C" void read_reset_cause(void) __attribute__((naked, used, section(".init3")));
extern "C" void read_reset_cause(void)
{
    reset_cause = MCUSR;
    MCUSR = 0;
    wdt_disable();
}

static volatile uint32_t clock_ms;

ISR(TIMER5_COMPA_vect)
{
    clock_ms++;
}

static uint32_t now_ms(void)
{
    uint8_t sreg = SREG;
    cli();
    uint32_t t = clock_ms;
    SREG = sreg;
    return t;
}

/* Receive ring: the ISR writes head, loop() reads tail. */
#define RX_SIZE 128u
static volatile uint8_t rx_ring[RX_SIZE];
static volatile uint8_t rx_head, rx_tail;
static volatile uint16_t rx_overruns;

ISR(USART0_RX_vect)
{
    uint8_t status = UCSR0A;
    uint8_t byte = UDR0;
    uint8_t next = (uint8_t)((rx_head + 1u) % RX_SIZE);
    if (status & _BV(DOR0)) {
        rx_overruns++;
    }
    if (next == rx_tail) {
        rx_overruns++;
        return;
    }
    rx_ring[rx_head] = byte;
    rx_head = next;
}

/* Transmit ring: loop() writes head, the data-register-empty ISR reads tail. */
#define TX_SIZE 128u
static volatile uint8_t tx_ring[TX_SIZE];
static volatile uint8_t tx_head, tx_tail;

ISR(USART0_UDRE_vect)
{
    if (tx_tail == tx_head) {
        UCSR0B &= (uint8_t)~_BV(UDRIE0);
        return;
    }
    UDR0 = tx_ring[tx_tail];
    tx_tail = (uint8_t)((tx_tail + 1u) % TX_SIZE);
}

static uint8_t tx_sequence;

/* Queue a whole frame or none of it: a cut frame would only cost the host a resync. */
static void send_frame(gw_frame_t *frame)
{
    uint8_t bytes[GW_MAX_FRAME];
    frame->sequence = tx_sequence;
    size_t n = gw_encode(frame, bytes, sizeof bytes);
    uint8_t used = (uint8_t)((tx_head - tx_tail + TX_SIZE) % TX_SIZE);
    if (n == 0 || n > TX_SIZE - 1u - used) {
        return;
    }
    tx_sequence++;
    for (size_t i = 0; i < n; i++) {
        tx_ring[tx_head] = bytes[i];
        tx_head = (uint8_t)((tx_head + 1u) % TX_SIZE);
    }
    UCSR0B |= _BV(UDRIE0);
}

static void write_outputs(const uint16_t pulse_us[GW_MOTORS])
{
    /* Fast PWM: the pin is high from BOTTOM to the compare match, OCR + 1 ticks. */
    OCR4A = (uint16_t)(pulse_us[0] * PWM_TICKS_PER_US - 1u);
    OCR4B = (uint16_t)(pulse_us[1] * PWM_TICKS_PER_US - 1u);
    OCR4C = (uint16_t)(pulse_us[2] * PWM_TICKS_PER_US - 1u);
    OCR3A = (uint16_t)(pulse_us[3] * PWM_TICKS_PER_US - 1u);
}

static void setup_outputs(const uint16_t pulse_us[GW_MOTORS])
{
    /* Stopped and in normal mode, the compare registers take a write at once (the
     * Arduino core's init() leaves these timers running in a buffered PWM mode). */
    TCCR4B = 0;
    TCCR3B = 0;
    TCCR4A = 0;
    TCCR3A = 0;
    write_outputs(pulse_us);
    /* Mode 14, fast PWM with TOP = ICRn, clear on compare match, clock / 8. */
    ICR4 = PWM_TOP;
    ICR3 = PWM_TOP;
    TCCR4A = _BV(COM4A1) | _BV(COM4B1) | _BV(COM4C1) | _BV(WGM41);
    TCCR3A = _BV(COM3A1) | _BV(WGM31);
    TCNT4 = 0;
    TCNT3 = 0;
    DDRH |= _BV(PH3) | _BV(PH4) | _BV(PH5);
    DDRE |= _BV(PE3);
    DDRB |= _BV(PB7);
    TCCR4B = _BV(WGM43) | _BV(WGM42) | _BV(CS41);
    TCCR3B = _BV(WGM33) | _BV(WGM32) | _BV(CS31);
}

static void setup_clock(void)
{
    /* Timer5, CTC, clock / 64, 250 counts: a 1 ms tick. */
    TCCR5A = 0;
    OCR5A = (uint16_t)(F_CPU / 64UL / 1000UL - 1UL);
    TCNT5 = 0;
    TIMSK5 = _BV(OCIE5A);
    TCCR5B = _BV(WGM52) | _BV(CS51) | _BV(CS50);
}

static void setup_uart(void)
{
    UCSR0A = _BV(U2X0);
    UBRR0 = (uint16_t)(F_CPU / 8UL / UART_BAUD - 1UL);
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);
    UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);
}

static void setup_adc(void)
{
    /* AVcc reference, channel 0, clock / 128 = 125 kHz; one conversion takes about 104 us. */
    ADMUX = _BV(REFS0);
    ADCSRB = 0;
    ADCSRA = _BV(ADEN) | _BV(ADPS2) | _BV(ADPS1) | _BV(ADPS0) | _BV(ADSC);
}

static gw_logic_t logic;
static gw_decoder_t decoder;
static uint16_t battery_adc;
static uint32_t last_telemetry_ms;

void setup(void)
{
    cli();
    gw_logic_init(&logic, (reset_cause & _BV(WDRF)) ? 1 : 0);
    setup_outputs(logic.pulse_us); /* the minimum pulse from the first period on */
    wdt_enable(WDTO_60MS);
    gw_decoder_init(&decoder);
    setup_uart();
    setup_adc();
    setup_clock();
    sei();
}

static void take_received_bytes(uint32_t now)
{
    while (rx_tail != rx_head) {
        uint8_t byte = rx_ring[rx_tail];
        rx_tail = (uint8_t)((rx_tail + 1u) % RX_SIZE);
        gw_decoder_push(&decoder, byte);
        gw_frame_t frame;
        while (gw_decoder_next(&decoder, &frame)) {
            gw_frame_t ack;
            if (gw_logic_on_frame(&logic, &frame, now, &ack)) {
                send_frame(&ack);
            }
        }
    }
}

void loop(void)
{
    wdt_reset();
    uint32_t now = now_ms();
    take_received_bytes(now);
    gw_logic_tick(&logic, now);
    write_outputs(logic.pulse_us);
    uint8_t led = (logic.flags & GW_FLAG_LED) ? _BV(PB7) : 0;
    if ((PORTB & _BV(PB7)) != led) {
        PORTB ^= _BV(PB7);
    }
    if (!(ADCSRA & _BV(ADSC))) {
        battery_adc = ADC;
        ADCSRA |= _BV(ADSC);
    }
    if ((uint32_t)(now - last_telemetry_ms) >= GW_TELEMETRY_PERIOD_MS) {
        last_telemetry_ms = now;
        uint8_t sreg = SREG;
        cli();
        uint16_t overruns = rx_overruns;
        SREG = sreg;
        gw_frame_t telemetry;
        gw_logic_telemetry(&logic, &decoder, now, battery_adc, overruns, &telemetry);
        send_frame(&telemetry);
    }
}
