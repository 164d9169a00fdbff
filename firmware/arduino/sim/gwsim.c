/*
 * gwsim: the ESC gateway sketch on a simulated ATmega2560 (libsimavr).
 *
 * Loads the sketch's ELF, bridges UART0, sets the battery input on ADC0 and
 * measures the four ESC outputs and the LED from pin changes, in simulated
 * cycles at 16 MHz.
 *
 *   gwsim FIRMWARE.elf            scripted: one command a line on stdin, one
 *                                 answer a line on stdout (see usage());
 *                                 simulated time only moves on "run"
 *   gwsim --pty FIRMWARE.elf      UART0 on a fresh pseudo-terminal, real time;
 *                                 prints "pty /dev/pts/N", then a line each
 *                                 time an output or the LED changes ("state")
 *                                 and each time host bytes arrive ("rx"); still
 *                                 reads "adc", "pulses", "pin", "quit" on stdin,
 *                                 and exits ORPHAN_LINGER_S after stdin closes
 */
#define _DEFAULT_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <pty.h>
#include <signal.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include <simavr/avr_adc.h>
#include <simavr/avr_ioport.h>
#include <simavr/avr_uart.h>
#include <simavr/sim_avr.h>
#include <simavr/sim_elf.h>
#include <simavr/sim_irq.h>

#define F_CPU_HZ 16000000u
#define CYCLES_PER_US (F_CPU_HZ / 1000000u)

/* The sketch's outputs: M1..M4, then the LED. */
typedef struct {
    char port;
    int bit;
    const char *name;
} pin_name_t;

static const pin_name_t OUTPUT_PINS[] = {
    {'H', 3, "M1 D6"}, {'H', 4, "M2 D7"}, {'H', 5, "M3 D8"}, {'E', 3, "M4 D5"},
};
#define N_OUTPUTS 4

typedef struct {
    int level;
    avr_cycle_count_t rise, fall;
    avr_cycle_count_t high_cycles, period_cycles; /* of the last complete pulse */
    unsigned long rises;
} pin_watch_t;

static avr_t *avr;
static pin_watch_t outputs[N_OUTPUTS];
static int led_level;
static unsigned long led_changes;

/* Bytes waiting to enter UART0, paced by the UART's own flow control. */
static uint8_t rx_queue[65536];
static size_t rx_head, rx_tail;
static int uart_xoff;
static avr_irq_t *uart_input;

/* Bytes the sketch sent, collected until read. */
static uint8_t tx_buf[65536];
static size_t tx_len;

/* An injected hang: the original instruction word to put back after the reset. */
static int hang_active;
static uint32_t hang_addr;
static uint8_t hang_saved[2];

static void quiet_logger(avr_t *a, const int level, const char *format, va_list ap)
{
    (void)a;
    if (level <= LOG_ERROR) {
        vfprintf(stderr, format, ap);
    }
}

static void on_output(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    pin_watch_t *w = &outputs[(intptr_t)param];
    int level = value ? 1 : 0;
    if (level == w->level) {
        return;
    }
    w->level = level;
    if (level) {
        if (w->rises) {
            w->period_cycles = avr->cycle - w->rise;
        }
        w->rise = avr->cycle;
        w->rises++;
    } else if (w->rises) {
        w->fall = avr->cycle;
        w->high_cycles = w->fall - w->rise;
    }
}

static void on_led(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    int level = value ? 1 : 0;
    if (level != led_level) {
        led_level = level;
        led_changes++;
    }
}

static void on_uart_output(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    if (tx_len < sizeof tx_buf) {
        tx_buf[tx_len++] = (uint8_t)value;
    }
}

static void on_uart_xon(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)value;
    (void)param;
    uart_xoff = 0;
}

static void on_uart_xoff(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)value;
    (void)param;
    uart_xoff = 1;
}

static void set_adc_mv(uint32_t mv)
{
    avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0), mv);
}

static void feed_uart(void)
{
    while (!uart_xoff && rx_tail != rx_head) {
        uint8_t byte = rx_queue[rx_tail];
        rx_tail = (rx_tail + 1) % sizeof rx_queue;
        avr_raise_irq(uart_input, byte);
    }
}

static void restore_after_reset(void)
{
    /* The reset vector is at 0: once the core restarts there, the hang was
     * cured by the watchdog, and the sketch must find its code intact. */
    if (hang_active && avr->pc == 0) {
        memcpy(avr->flash + hang_addr, hang_saved, 2);
        hang_active = 0;
    }
}

/* Run until the cycle counter reaches target; returns 0, or -1 if the core stopped. */
static int run_until(avr_cycle_count_t target)
{
    while (avr->cycle < target) {
        feed_uart();
        int state = avr_run(avr);
        restore_after_reset();
        if (state == cpu_Done || state == cpu_Crashed) {
            return -1;
        }
    }
    return 0;
}

static double us_of(avr_cycle_count_t cycles)
{
    return (double)cycles / CYCLES_PER_US;
}

static void print_pulses(FILE *out)
{
    fprintf(out, "pulses t_us=%.3f high_us=", us_of(avr->cycle));
    for (int i = 0; i < N_OUTPUTS; i++) {
        fprintf(out, "%s%.3f", i ? "," : "", us_of(outputs[i].high_cycles));
    }
    fprintf(out, " period_us=");
    for (int i = 0; i < N_OUTPUTS; i++) {
        fprintf(out, "%s%.3f", i ? "," : "", us_of(outputs[i].period_cycles));
    }
    fprintf(out, " last_fall_us=");
    for (int i = 0; i < N_OUTPUTS; i++) {
        fprintf(out, "%s%.3f", i ? "," : "", us_of(outputs[i].fall));
    }
    fprintf(out, "\n");
}

static int hex_value(int c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

static int queue_hex(const char *hex)
{
    size_t n = strlen(hex);
    if (n % 2) {
        return -1;
    }
    for (size_t i = 0; i < n; i += 2) {
        int hi = hex_value(hex[i]), lo = hex_value(hex[i + 1]);
        if (hi < 0 || lo < 0) {
            return -1;
        }
        size_t next = (rx_head + 1) % sizeof rx_queue;
        if (next == rx_tail) {
            return -1;
        }
        rx_queue[rx_head] = (uint8_t)(hi << 4 | lo);
        rx_head = next;
    }
    return 0;
}

static void inject_hang(void)
{
    /* rjmp .-2 (0xCFFF, little-endian) at the current instruction: the main
     * code spins there, interrupts still run, and only the watchdog ends it. */
    hang_addr = avr->pc;
    memcpy(hang_saved, avr->flash + hang_addr, 2);
    avr->flash[hang_addr] = 0xFF;
    avr->flash[hang_addr + 1] = 0xCF;
    hang_active = 1;
}

static int pin_level(char port, int bit)
{
    avr_ioport_state_t state;
    if (avr_ioctl(avr, AVR_IOCTL_IOPORT_GETSTATE(port), &state) < 0) {
        return -1;
    }
    return (state.port >> bit) & 1;
}

static void usage(void)
{
    fprintf(stderr,
            "usage: gwsim [--pty] FIRMWARE.elf\n"
            "commands (one a line):\n"
            "  run US        advance simulated time by US microseconds   -> ok t_us=T\n"
            "  send HEX      queue bytes for UART0                        -> ok\n"
            "  adc MV        set the ADC0 input in millivolts             -> ok\n"
            "  pulses        last complete pulse of M1..M4 [us]          -> pulses ...\n"
            "  pin PB        port letter and bit, e.g. pin B7             -> pin LEVEL CHANGES\n"
            "  rx            bytes the sketch sent since the last rx      -> rx HEX\n"
            "  hang          make the main code spin where it is          -> ok\n"
            "  time          simulated time                               -> ok t_us=T\n"
            "  quit\n");
}

/* One command; returns 1 to quit. Unknown or bad commands answer "error ...". */
static int command(char *line, FILE *out)
{
    char *verb = strtok(line, " \t\r\n");
    char *arg = strtok(NULL, " \t\r\n");
    if (!verb) {
        fprintf(out, "error empty command\n");
    } else if (!strcmp(verb, "quit")) {
        return 1;
    } else if (!strcmp(verb, "run") && arg) {
        avr_cycle_count_t target = avr->cycle + (avr_cycle_count_t)strtoull(arg, NULL, 10) * CYCLES_PER_US;
        if (run_until(target) < 0) {
            fprintf(out, "error core stopped at t_us=%.3f\n", us_of(avr->cycle));
        } else {
            fprintf(out, "ok t_us=%.3f\n", us_of(avr->cycle));
        }
    } else if (!strcmp(verb, "time")) {
        fprintf(out, "ok t_us=%.3f\n", us_of(avr->cycle));
    } else if (!strcmp(verb, "send") && arg) {
        fprintf(out, queue_hex(arg) ? "error bad hex or queue full\n" : "ok\n");
    } else if (!strcmp(verb, "adc") && arg) {
        set_adc_mv((uint32_t)strtoul(arg, NULL, 10));
        fprintf(out, "ok\n");
    } else if (!strcmp(verb, "pulses")) {
        print_pulses(out);
    } else if (!strcmp(verb, "pin") && arg && strlen(arg) == 2) {
        int level = pin_level(arg[0], arg[1] - '0');
        if (level < 0) {
            fprintf(out, "error no port %c\n", arg[0]);
        } else {
            unsigned long changes = (arg[0] == 'B' && arg[1] == '7') ? led_changes : 0;
            fprintf(out, "pin %d %lu\n", level, changes);
        }
    } else if (!strcmp(verb, "rx")) {
        fprintf(out, "rx ");
        for (size_t i = 0; i < tx_len; i++) {
            fprintf(out, "%02x", tx_buf[i]);
        }
        fprintf(out, "\n");
        tx_len = 0;
    } else if (!strcmp(verb, "hang")) {
        inject_hang();
        fprintf(out, "ok\n");
    } else {
        fprintf(out, "error unknown command %s\n", verb);
    }
    fflush(out);
    return 0;
}

static int scripted(void)
{
    char line[1 << 17];
    while (fgets(line, sizeof line, stdin)) {
        if (command(line, stdout)) {
            break;
        }
    }
    return 0;
}

/* Seconds the board keeps running after its parent closed stdin (sitl/gateway_emulator.py: the same). */
#define ORPHAN_LINGER_S 5.0

static double wall_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + ts.tv_nsec * 1e-9;
}

static void print_state_if_changed(void)
{
    static long shown[N_OUTPUTS + 1] = {-1, -1, -1, -1, -1};
    long now[N_OUTPUTS + 1];
    int changed = 0;
    for (int i = 0; i < N_OUTPUTS; i++) {
        /* Whole microseconds: simulated edges jitter by a few cycles. */
        now[i] = (long)(us_of(outputs[i].high_cycles) + 0.5);
    }
    now[N_OUTPUTS] = led_level;
    for (int i = 0; i <= N_OUTPUTS; i++) {
        changed |= now[i] != shown[i];
        shown[i] = now[i];
    }
    if (changed) {
        printf("state t_us=%.0f pulse_us=%ld,%ld,%ld,%ld led=%ld\n", us_of(avr->cycle),
               now[0], now[1], now[2], now[3], now[N_OUTPUTS]);
        fflush(stdout);
    }
}

static int pty_mode(void)
{
    int master, slave;
    char name[256];
    struct termios raw;
    if (openpty(&master, &slave, name, NULL, NULL) < 0) {
        perror("openpty");
        return 1;
    }
    /* Raw both ways; keep the slave open ourselves so the master never reads
     * EIO (and never spins) while no client has it open. */
    tcgetattr(slave, &raw);
    cfmakeraw(&raw);
    tcsetattr(slave, TCSANOW, &raw);
    fcntl(master, F_SETFL, fcntl(master, F_GETFL) | O_NONBLOCK);
    fcntl(STDIN_FILENO, F_SETFL, fcntl(STDIN_FILENO, F_GETFL) | O_NONBLOCK);
    printf("pty %s\n", name);
    fflush(stdout);

    const avr_cycle_count_t chunk = 250 * CYCLES_PER_US; /* 250 us: the bridge's latency */
    const double start = wall_s();
    const avr_cycle_count_t start_cycle = avr->cycle;
    char line[4096];
    size_t line_len = 0;
    int stdin_open = 1;
    double orphaned_at = -1.0;
    for (;;) {
        /* A parent that died (stdin closed) leaves the board running, as a killed
         * host leaves the real one, for long enough to watch its failsafe. */
        if (orphaned_at >= 0.0 && wall_s() - orphaned_at > ORPHAN_LINGER_S) {
            return 0;
        }
        uint8_t buf[512];
        ssize_t n = read(master, buf, sizeof buf);
        if (n > 0) {
            /* When host bytes reached the board, in its time: what a failsafe bound is measured from. */
            printf("rx t_us=%.0f n=%zd\n", us_of(avr->cycle), n);
            fflush(stdout);
        }
        for (ssize_t i = 0; i < n; i++) {
            size_t next = (rx_head + 1) % sizeof rx_queue;
            if (next != rx_tail) {
                rx_queue[rx_head] = buf[i];
                rx_head = next;
            }
        }
        if (run_until(avr->cycle + chunk) < 0) {
            fprintf(stderr, "gwsim: core stopped\n");
            return 1;
        }
        if (tx_len) {
            ssize_t w = write(master, tx_buf, tx_len);
            (void)w; /* a full pty buffer drops bytes, as a disconnected USB port would */
            tx_len = 0;
        }
        print_state_if_changed();
        while (stdin_open) {
            char c;
            ssize_t r = read(STDIN_FILENO, &c, 1);
            if (r == 0) {
                stdin_open = 0;
                orphaned_at = wall_s();
                break;
            }
            if (r < 0) {
                break;
            }
            if (c == '\n' || line_len + 1 >= sizeof line) {
                line[line_len] = 0;
                line_len = 0;
                if (command(line, stdout)) {
                    return 0;
                }
            } else {
                line[line_len++] = c;
            }
        }
        double ahead = us_of(avr->cycle - start_cycle) * 1e-6 - (wall_s() - start);
        if (ahead > 0) {
            struct timespec ts = {(time_t)ahead, (long)((ahead - (time_t)ahead) * 1e9)};
            nanosleep(&ts, NULL);
        }
    }
}

int main(int argc, char **argv)
{
    int pty = 0;
    const char *elf = NULL;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--pty")) {
            pty = 1;
        } else if (!strcmp(argv[i], "--help")) {
            usage();
            return 0;
        } else {
            elf = argv[i];
        }
    }
    if (!elf) {
        usage();
        return 2;
    }
    avr_global_logger_set(quiet_logger);
    elf_firmware_t firmware;
    memset(&firmware, 0, sizeof firmware);
    if (elf_read_firmware(elf, &firmware) != 0) {
        fprintf(stderr, "gwsim: cannot read %s\n", elf);
        return 2;
    }
    avr = avr_make_mcu_by_name("atmega2560");
    if (!avr) {
        fprintf(stderr, "gwsim: this libsimavr has no atmega2560\n");
        return 2;
    }
    avr_init(avr);
    firmware.frequency = F_CPU_HZ;
    avr_load_firmware(avr, &firmware);
    avr->frequency = F_CPU_HZ;
    avr->vcc = avr->avcc = avr->aref = 5000;

    uint32_t flags = 0;
    avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
    flags &= ~(uint32_t)AVR_UART_FLAG_STDIO;
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    uart_input = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
                            on_uart_output, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON),
                            on_uart_xon, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF),
                            on_uart_xoff, NULL);
    for (intptr_t i = 0; i < N_OUTPUTS; i++) {
        avr_irq_register_notify(
            avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(OUTPUT_PINS[i].port), OUTPUT_PINS[i].bit),
            on_output, (void *)i);
    }
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('B'), 7), on_led, NULL);
    set_adc_mv(0);
    signal(SIGPIPE, SIG_IGN);
    return pty ? pty_mode() : scripted();
}
