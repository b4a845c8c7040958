/* pfpa_fil.c -- firmware in the loop: the real pfpa_rig ELF in simavr, its UART0 on a
 * pseudo-terminal, its ADC inputs and valve output exchanged with a plant process.
 *
 *   pfpa_fil --elf ../build/pfpa_rig.elf [--speed 0] [--gate-ms 100] [--silent-ms 2000]
 *            [--link /tmp/pfpa-fil] [--static ADC0_CODE ADC1_CODE]
 *
 * On start it prints one text line on stdout, "PTY /dev/pts/N\n", then:
 *
 * - the host opens /dev/pts/N with pyserial exactly as it opens a board's /dev/ttyACM0
 *   (the baud rate of a pty is ignored; the bytes are paced at 1 Mbaud inside simavr:
 *   one byte into the simulated USART every 160 cycles);
 * - unless --static is given, every simulated millisecond (16,000 cycles; once the
 *   firmware's 1 kHz control interrupt runs, 15,000 cycles after each of its entries, so
 *   that the plant steps with the command the tick just wrote and the next tick's
 *   conversions read the codes it returns, whatever the phase the boot left) the harness
 *   writes a 12-byte record to stdout, {u32 ms, u16 OCR4A, u16 ICR4, u8 PORTA, u8 0,
 *   u16 0}, and blocks until the plant process answers on stdin with 8 bytes
 *   {u16 adc0_code, u16 adc1_code, u8 command (0 continue, 1 quit), 3 x u8 0}: the
 *   10-bit ADC codes a real ATmega2560 would convert on A0 (position) and A1 (pressure)
 *   during the next millisecond. The plant process owns the physics and the sensor
 *   models (pfpa_blocks); this file only moves numbers.
 * - --speed S throttles simulated time to S x wall-clock time; 0 (default) runs
 *   unthrottled, as fast as simavr and the plant process go.
 * - --gate-ms G (default 100; 0: no gate) gates simulated time on the host: once G
 *   simulated ms have passed since the last byte from the host, the simulation waits
 *   (in wall time) for the host's next byte, so a live host, however slow or busy, is
 *   never more than G simulated ms silent to the firmware (G below its 250 ms heartbeat
 *   timeout). A host silent for --silent-ms M of wall time (default 2000) is taken to
 *   be gone: the gate opens until its next byte, simulated time runs on, and the
 *   firmware's heartbeat timeout trips in simulated time as on a bench.
 *
 * Exits when the plant process closes its pipe or says quit, on SIGTERM/SIGINT, or
 * when the simulated CPU stops. Statistics go to stderr at exit.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "sim_avr.h"
#include "sim_elf.h"
#include "sim_irq.h"
#include "sim_cycle_timers.h"
#include "avr_uart.h"
#include "avr_adc.h"
#include "sim_interrupts.h"

#define F_CPU_HZ 16000000ULL
#define MS_CYCLES 16000u
#define UART_BYTE_CYCLES 160u           /* 10 bits at 1 Mbaud */
#define OCR4A_ADDR 0xA8
#define ICR4_ADDR 0xA6
#define PORTA_ADDR 0x22
#define AVCC_MV 5000u
#define VEC_TIMER1_COMPA 17
/* the exchange this many cycles after each control-interrupt entry: after the tick's valve
 * write (a PIDSMC tick ends ~9,500 cycles in), before the next tick's conversions start */
#define EXCHANGE_PHASE_CYCLES 15000u

static avr_t *avr;
static int pty_master = -1, pty_slave = -1;
static int plant_mode = 1;
static uint16_t static_code[2];
static double speed = 0.0;
static uint32_t gate_ms = 100, silent_wall_ms = 2000;
static uint64_t last_host_ms, gate_waits, gate_opened;
static int gate_open;               /* the host was silent for silent_wall_ms: not gated */
static volatile sig_atomic_t quit;
static int plant_out = -1;          /* our stdout; fd 1 itself goes to stderr (simavr prints) */
static avr_irq_t *uart_in, *adc_irq[2];

/* host -> firmware bytes (from the pty), fed one per UART byte time */
static uint8_t in_ring[1 << 16];
static uint32_t in_head, in_tail;
/* firmware -> host bytes, written to the pty once per simulated ms */
static uint8_t out_ring[1 << 20];
static uint32_t out_head, out_tail;
static uint64_t out_dropped, bytes_in, bytes_out, ms_count, behind_resets;
static struct timespec wall0;

static void on_signal(int sig) { (void)sig; quit = 1; }

static double wall_s(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)(t.tv_sec - wall0.tv_sec) + 1e-9 * (double)(t.tv_nsec - wall0.tv_nsec);
}

/* The millivolts that make simavr 1.6 convert exactly `code` with AVcc as reference:
 * it computes code = mV * 1023 / AVcc (integer division), so take the smallest mV that
 * reaches the code. (A real ATmega: code = floor(V * 1024 / Vref); the plant process
 * computes that code; this only undoes simavr's scale.) */
static uint32_t mv_for_code(uint16_t code) {
    if (code > 1023) code = 1023;
    return (uint32_t)(((uint64_t)code * AVCC_MV + 1022u) / 1023u);
}

static void set_adc(const uint16_t code[2]) {
    for (int i = 0; i < 2; i++) avr_raise_irq(adc_irq[i], mv_for_code(code[i]));
}

static void uart_out(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq; (void)param;
    if (out_head - out_tail >= sizeof out_ring) { out_dropped++; return; }
    out_ring[out_head++ & (sizeof out_ring - 1)] = (uint8_t)value;
}

static void pump_pty(void) {
    /* firmware -> host */
    while (out_tail != out_head) {
        uint32_t t = out_tail & (sizeof out_ring - 1);
        uint32_t n = out_head - out_tail;
        if (n > sizeof out_ring - t) n = sizeof out_ring - t;
        ssize_t w = write(pty_master, out_ring + t, n);
        if (w <= 0) break;              /* EAGAIN: the host is not reading; keep for later */
        out_tail += (uint32_t)w;
        bytes_out += (uint64_t)w;
    }
    /* host -> firmware */
    for (;;) {
        uint32_t space = sizeof in_ring - (in_head - in_tail);
        if (space == 0) break;
        uint32_t h = in_head & (sizeof in_ring - 1);
        uint32_t n = space < sizeof in_ring - h ? space : sizeof in_ring - h;
        ssize_t r = read(pty_master, in_ring + h, n);
        if (r <= 0) break;              /* EAGAIN, or EIO while no host has the pty open */
        in_head += (uint32_t)r;
        bytes_in += (uint64_t)r;
        last_host_ms = ms_count;        /* the host is alive at this simulated ms */
        gate_open = 0;
    }
}

static avr_cycle_count_t uart_feed(avr_t *a, avr_cycle_count_t when, void *param) {
    (void)a; (void)param;
    if (in_tail != in_head) {
        avr_raise_irq(uart_in, in_ring[in_tail & (sizeof in_ring - 1)]);
        in_tail++;
    }
    return when + UART_BYTE_CYCLES;
}

static int read_full(int fd, void *buf, size_t n) {
    uint8_t *p = buf;
    while (n) {
        ssize_t r = read(fd, p, n);
        if (r < 0 && errno == EINTR) { if (quit) return -1; continue; }
        if (r <= 0) return -1;
        p += r;
        n -= (size_t)r;
    }
    return 0;
}

static int write_full(int fd, const void *buf, size_t n) {
    const uint8_t *p = buf;
    while (n) {
        ssize_t w = write(fd, p, n);
        if (w < 0 && errno == EINTR) continue;
        if (w <= 0) return -1;
        p += w;
        n -= (size_t)w;
    }
    return 0;
}

static uint16_t reg16(unsigned addr) {
    return (uint16_t)(avr->data[addr] | (avr->data[addr + 1] << 8));
}

/* The gate (see --gate-ms): wait, in wall time, for the host's next byte once gate_ms
 * simulated ms have passed without one; open the gate after silent_wall_ms of wall
 * time without any. */
static void gate_on_host(void) {
    if (!gate_ms || gate_open || ms_count - last_host_ms < gate_ms) return;
    gate_waits++;
    double t0 = wall_s();
    while (!quit && ms_count - last_host_ms >= gate_ms) {
        double left_ms = (double)silent_wall_ms - (wall_s() - t0) * 1e3;
        if (left_ms <= 0.0) { gate_open = 1; gate_opened++; return; }
        struct pollfd pfd = {pty_master, POLLIN, 0};
        int wait = left_ms < 10.0 ? (int)left_ms + 1 : 10;  /* 10 ms: see quit soon */
        if (poll(&pfd, 1, wait) < 0 && errno != EINTR) return;
        pump_pty();
    }
}

static avr_cycle_count_t every_ms(avr_t *a, avr_cycle_count_t when, void *param) {
    (void)a; (void)param;
    ms_count++;
    pump_pty();
    gate_on_host();
    if (plant_mode) {
        uint8_t rec[12] = {0};
        uint32_t ms = (uint32_t)ms_count;
        uint16_t ocr = reg16(OCR4A_ADDR), icr = reg16(ICR4_ADDR);
        memcpy(rec, &ms, 4);
        memcpy(rec + 4, &ocr, 2);
        memcpy(rec + 6, &icr, 2);
        rec[8] = avr->data[PORTA_ADDR];
        uint8_t ans[8];
        if (write_full(plant_out, rec, sizeof rec) || read_full(STDIN_FILENO, ans, sizeof ans)) {
            quit = 1;                   /* the plant process has gone */
        } else {
            uint16_t code[2];
            memcpy(code, ans, 4);
            set_adc(code);
            if (ans[4] == 1) quit = 1;
        }
    }
    if (speed > 0.0) {
        /* Throttle: simulated time never runs faster than speed x wall time, over any
         * stretch. When the simulation falls behind (a busy machine, a slow plant step)
         * the reference is moved instead of catching up in a burst: a burst would squeeze
         * the host's wall-clock heartbeats apart in simulated time and trip the firmware's
         * heartbeat timeout although the host is alive. */
        static uint64_t base_ms;
        static double base_wall;
        double now = wall_s();
        double ahead = (double)(ms_count - base_ms) * 1e-3 / speed - (now - base_wall);
        if (ahead > 0.0) {
            struct timespec ts = {(time_t)ahead, (long)((ahead - (double)(time_t)ahead) * 1e9)};
            nanosleep(&ts, NULL);
        } else if (ahead < -0.002) {
            base_ms = ms_count;
            base_wall = now;
            behind_resets++;
        }
    }
    return when + MS_CYCLES;
}

/* The control interrupt entered: the next exchange EXCHANGE_PHASE_CYCLES from now (this
 * replaces the free-running one; without ticks, e.g. while booting, it runs every ms). */
static void tick_entry(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq; (void)param;
    if (value) avr_cycle_timer_register(avr, EXCHANGE_PHASE_CYCLES, every_ms, NULL);
}

static int open_pty(const char *link) {
    pty_master = posix_openpt(O_RDWR | O_NOCTTY);
    if (pty_master < 0 || grantpt(pty_master) || unlockpt(pty_master)) return -1;
    const char *name = ptsname(pty_master);
    if (!name) return -1;
    /* keep the slave open ourselves so the master never sees EIO between host sessions */
    pty_slave = open(name, O_RDWR | O_NOCTTY);
    if (pty_slave < 0) return -1;
    struct termios t;
    if (tcgetattr(pty_slave, &t) == 0) {
        cfmakeraw(&t);
        tcsetattr(pty_slave, TCSANOW, &t);
    }
    fcntl(pty_master, F_SETFL, fcntl(pty_master, F_GETFL) | O_NONBLOCK);
    if (link) {
        unlink(link);
        if (symlink(name, link)) perror("symlink");
    }
    char line[256];
    int n = snprintf(line, sizeof line, "PTY %s\n", name);
    if (write_full(plant_out, line, (size_t)n)) return -1;
    return 0;
}

int main(int argc, char **argv) {
    const char *elf = "../build/pfpa_rig.elf", *link = NULL;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--elf") && i + 1 < argc) elf = argv[++i];
        else if (!strcmp(argv[i], "--speed") && i + 1 < argc) speed = atof(argv[++i]);
        else if (!strcmp(argv[i], "--link") && i + 1 < argc) link = argv[++i];
        else if (!strcmp(argv[i], "--gate-ms") && i + 1 < argc) gate_ms = (uint32_t)atol(argv[++i]);
        else if (!strcmp(argv[i], "--silent-ms") && i + 1 < argc) silent_wall_ms = (uint32_t)atol(argv[++i]);
        else if (!strcmp(argv[i], "--static") && i + 2 < argc) {
            plant_mode = 0;
            static_code[0] = (uint16_t)atoi(argv[++i]);
            static_code[1] = (uint16_t)atoi(argv[++i]);
        } else {
            fprintf(stderr, "usage: %s --elf FILE [--speed S] [--gate-ms G] [--silent-ms M] "
                    "[--link PATH] [--static ADC0_CODE ADC1_CODE]\n", argv[0]);
            return 2;
        }
    }
    if (gate_ms >= 250 || silent_wall_ms < 1 || silent_wall_ms > 600000) {
        fprintf(stderr, "--gate-ms %u must be below the firmware's 250 ms heartbeat timeout "
                "and --silent-ms %u in [1, 600000]\n", gate_ms, silent_wall_ms);
        return 2;
    }
    if (!(speed >= 0.0) || speed > 1000.0) {
        fprintf(stderr, "--speed %g is outside the allowed range [0, 1000] (0: unthrottled)\n", speed);
        return 2;
    }
    plant_out = dup(STDOUT_FILENO);
    dup2(STDERR_FILENO, STDOUT_FILENO);
    signal(SIGTERM, on_signal);
    signal(SIGINT, on_signal);
    signal(SIGPIPE, SIG_IGN);

    elf_firmware_t fw;
    memset(&fw, 0, sizeof fw);
    if (elf_read_firmware(elf, &fw)) { fprintf(stderr, "pfpa_fil: cannot read ELF %s\n", elf); return 2; }
    avr = avr_make_mcu_by_name("atmega2560");
    if (!avr) { fprintf(stderr, "pfpa_fil: this simavr has no atmega2560\n"); return 2; }
    avr_init(avr);
    avr->log = 0;
    avr_load_firmware(avr, &fw);
    avr->frequency = F_CPU_HZ;
    avr->vcc = avr->avcc = avr->aref = AVCC_MV;

    uint32_t f = 0;
    avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &f);
    f &= ~AVR_UART_FLAG_STDIO;
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &f);
    uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
                            uart_out, NULL);
    adc_irq[0] = avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0);
    adc_irq[1] = avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC1);

    if (open_pty(link)) { perror("pfpa_fil: pty"); return 2; }
    if (plant_mode) {
        /* the first codes, before the first simulated ms (the firmware's setup() reads them) */
        uint8_t ans[8];
        if (read_full(STDIN_FILENO, ans, sizeof ans)) { fprintf(stderr, "pfpa_fil: no plant\n"); return 2; }
        memcpy(static_code, ans, 4);
    }
    set_adc(static_code);
    avr_cycle_timer_register(avr, UART_BYTE_CYCLES, uart_feed, NULL);
    avr_cycle_timer_register(avr, MS_CYCLES, every_ms, NULL);
    avr_irq_t *t1 = avr_get_interrupt_irq(avr, VEC_TIMER1_COMPA);
    if (!t1) { fprintf(stderr, "pfpa_fil: no TIMER1_COMPA vector irq\n"); return 2; }
    avr_irq_register_notify(t1 + AVR_INT_IRQ_RUNNING, tick_entry, NULL);
    clock_gettime(CLOCK_MONOTONIC, &wall0);

    int state = cpu_Running;
    while (!quit) {
        state = avr_run(avr);
        if (state == cpu_Done || state == cpu_Crashed) break;
    }
    pump_pty();
    fprintf(stderr, "pfpa_fil: %s after %.3f s simulated (%.3f s wall), %llu B in, %llu B out, "
            "%llu B dropped (host not reading), fell behind real time %llu times, "
            "waited for the host %llu times, host silent (gate opened) %llu times\n",
            state == cpu_Crashed ? "CPU crashed" : state == cpu_Done ? "CPU done" : "stopped",
            (double)ms_count * 1e-3, wall_s(), (unsigned long long)bytes_in,
            (unsigned long long)bytes_out, (unsigned long long)out_dropped,
            (unsigned long long)behind_resets, (unsigned long long)gate_waits,
            (unsigned long long)gate_opened);
    if (link) unlink(link);
    return state == cpu_Crashed ? 3 : 0;
}
