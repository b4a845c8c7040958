/* pfpa_sim.c -- simavr harness: runs the real firmware ELF on a simulated ATmega2560 at
 * 16 MHz against a PFPA plant model, plays the host's side of the protocol, and checks
 * timing, telemetry continuity and every safety behaviour. Writes a JSON report.
 *
 *   pfpa_sim --elf build/pfpa_rig.elf [--seconds 12] [--size-json build/size.json]
 *            [--report build/report.json] [--traj-freq HZ] [--verbose]
 *            [--link-stress build/link_report.json]   (the overload scenarios instead)
 *
 * Exit status 0 only if every check passed. The checks are listed in the report under
 * "checks" (name -> true/false) with the numbers behind them.
 *
 * Host side: an independent C implementation of the frame format (bitwise CRC-16/
 * CCITT-FALSE, its own decoder), using only the layouts from protocol_gen.h.
 * Plant: the equations of pfpa_blocks.model.physics (force area, volume, calibrated stiffness
 * polynomial, Psi, isothermal chamber), explicit Euler at 10 us, in double.
 * Sensors: string pot on ADC0 (x = pos_gain * code), MPX5700GP on ADC1; valve: the
 * firmware's OCR4A register, decoded with the same null/span as the parameters sent.
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "sim_avr.h"
#include "sim_elf.h"
#include "sim_irq.h"
#include "sim_cycle_timers.h"
#include "sim_interrupts.h"
#include "avr_uart.h"
#include "avr_adc.h"
#include "avr_ioport.h"

#include "../pfpa_rig/protocol_gen.h"

#define F_CPU_HZ 16000000ULL
#define PLANT_DT_CYCLES 160              /* 10 us */
#define HOST_PERIOD_CYCLES 16000         /* host script runs every simulated ms */
#define UART_BYTE_CYCLES 160             /* 10 bits at 1 Mbaud */
#define OCR4A_ADDR 0xA8

#define VEC_TIMER1_COMPA 17
#define VEC_USART0_RX 25
#define VEC_USART0_UDRE 26
#define VEC_ADC 29

static avr_t *avr;
static int verbose;

/* ---------------------------------------------------------------- parameters sent ---- */
static pfpa_set_params_t P;             /* the valid parameter set used for the runs */

static void default_params(pfpa_set_params_t *p) {
    uint8_t buf[PFPA_SET_PARAMS_LEN];
    for (int i = 0; i < PFPA_SP_N_U8; i++) buf[i] = pfpa_sp_u8_default[i];
    for (int i = 0; i < PFPA_SP_N_FLOAT; i++) memcpy(buf + PFPA_SP_N_U8 + 4 * i, &pfpa_sp_default[i], 4);
    memcpy(p, buf, sizeof *p);
}

/* ---------------------------------------------------------------- plant ------------- */
static struct {
    double x, v, p;                      /* m, m/s, Pa abs */
    double u;                            /* valve command seen [-1, 1] */
    int force_x;                         /* sensor override (position fault injection) */
    double forced_x;
    int held;                            /* at rest, not integrated (plant_hold_at_reference) */
} plant;

static double psi(double pu, double pd) {
    double g = P.gamma, R = P.gas_constant;
    if (!(pd < pu)) return 0.0;
    double c1 = sqrt(g / R * pow(2.0 / (g + 1.0), (g + 1.0) / (g - 1.0)));
    double c2 = sqrt(2.0 * g / (R * (g - 1.0)));
    double cr = pow(2.0 / (g + 1.0), g / (g - 1.0));
    double scale = P.discharge_coefficient * pu / sqrt(P.temperature);
    double r = pd / pu;
    if (r <= cr) return c1 * scale;
    return c2 * scale * pow(r, 1.0 / g) * sqrt(fmax(1.0 - pow(r, (g - 1.0) / g), 0.0));
}

/* The actuator at x: force area af = dV/dx [m^2], spring force kx [N]; returns V [m^3]. */
static double plant_geometry(double x, double *af, double *kx) {
    const double pi = 3.14159265358979323846;
    double n2 = 4.0 * pi * P.turns * P.turns;
    double L = P.length0 - x, b = P.fiber_length;
    double z = x / 0.0254;
    double poly = 18.2 + z * (-4.72 + z * (0.430 + z * (-0.0184 + z * 0.000339)));
    *af = (3.0 * L * L - b * b) / n2;
    *kx = P.stiffness_scale * poly * x;
    return L * (b * b - L * L) / n2;
}

/* The plant at rest at x [m] at its equilibrium pressure, held there until the valve
 * leaves its safe state. A bench rig rests vented at x = 0 (where the default mounting's
 * potentiometer reads code 51, off its rails: check start_from_rest); as the FIL rig
 * does, each other START of the script finds the plant at rest on the reference offset. */
static void plant_hold_at(double x) {
    double af, kx;
    plant.x = x;
    plant.v = 0.0;
    plant_geometry(plant.x, &af, &kx);
    plant.p = P.p_atm + kx / af;
    plant.held = 1;
}
static void plant_hold_at_reference(void) { plant_hold_at(P.traj_offset); }

static void plant_step(double dt) {
    const double pi = 3.14159265358979323846;
    double n2 = 4.0 * pi * P.turns * P.turns;
    double L = P.length0 - plant.x, b = P.fiber_length;
    double af, kx;
    double V = plant_geometry(plant.x, &af, &kx);
    double F = af * (plant.p - P.p_atm);
    double acc = (F - P.damping * plant.v - kx) / P.mass;
    double area = fmax(-1.0, fmin(1.0, plant.u)) * P.valve_area_max;
    double mdot = area >= 0 ? area * psi(P.p_tank, plant.p) : area * psi(plant.p, P.p_atm);
    double dVdt = -(b * b - 3.0 * L * L) / n2 * plant.v;
    double dp = (P.gas_constant * P.temperature * mdot - plant.p * dVdt) / V;
    plant.v += acc * dt;                 /* semi-implicit Euler */
    plant.x += plant.v * dt;
    plant.p += dp * dt;
    if (plant.x < 0.0) { plant.x = 0.0; if (plant.v < 0) plant.v = 0; }   /* end stop */
}

static avr_irq_t *adc_irq[2];

static void sensors_to_adc(void) {
    double x = plant.force_x ? plant.forced_x : plant.x;
    double code_x = (x - P.pos_offset) / P.pos_gain;              /* 0..1023 */
    double vx = code_x * 5.0 / 1024.0;
    double pk = (plant.p - P.p_atm) / 1000.0;
    double vp = 5.0 * (0.0012858 * pk + 0.04);
    vx = fmin(fmax(vx, 0.0), 5.0);
    vp = fmin(fmax(vp, 0.0), 5.0);
    /* simavr converts mV to a code with 1023/AVCC; scale so it gives the real 1024/Vref,
     * and reach the top code (the real ADC reads 1023 from Vref 1023/1024 up) */
    avr_raise_irq(adc_irq[0], vx >= 5.0 * 1023.0 / 1024.0 ? 5000u : (uint32_t)lround(vx * 1000.0 * 1023.0 / 1024.0));
    avr_raise_irq(adc_irq[1], vp >= 5.0 * 1023.0 / 1024.0 ? 5000u : (uint32_t)lround(vp * 1000.0 * 1023.0 / 1024.0));
}

static double valve_u_from_ocr(void) {
    uint16_t ocr = (uint16_t)(avr->data[OCR4A_ADDR] | (avr->data[OCR4A_ADDR + 1] << 8));
    double duty = ocr / (double)PFPA_PWM_TOP;
    return (duty - P.valve_null) / P.valve_span;
}

static uint16_t ocr4a(void) {
    return (uint16_t)(avr->data[OCR4A_ADDR] | (avr->data[OCR4A_ADDR + 1] << 8));
}

static uint16_t vent_counts(void);
static avr_cycle_count_t plant_timer(avr_t *a, avr_cycle_count_t when, void *param) {
    (void)a; (void)param;
    plant.u = valve_u_from_ocr();
    if (plant.held && ocr4a() != vent_counts()) plant.held = 0;
    if (!plant.held)
        for (int i = 0; i < 2; i++) plant_step(PLANT_DT_CYCLES / 2.0 / F_CPU_HZ);
    sensors_to_adc();
    return when + PLANT_DT_CYCLES;
}

static void adc_trigger(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq; (void)value; (void)param;
    sensors_to_adc();
}

/* ---------------------------------------------------------------- host frames -------- */
static uint16_t crc16(const uint8_t *d, int n) {
    uint16_t crc = 0xFFFF;
    for (int i = 0; i < n; i++) {
        crc ^= (uint16_t)d[i] << 8;
        for (int k = 0; k < 8; k++) crc = (crc & 0x8000) ? (uint16_t)((crc << 1) ^ 0x1021) : (uint16_t)(crc << 1);
    }
    return crc;
}

static uint8_t txq[65536];
static int txq_head, txq_tail;
static uint16_t host_seq;
static avr_irq_t *uart_in;

static void host_send(uint8_t type, const void *payload, uint8_t len) {
    uint8_t f[PFPA_HEADER_LEN + 256 + 2];
    f[0] = PFPA_SYNC0; f[1] = PFPA_SYNC1; f[2] = type; f[3] = len;
    f[4] = (uint8_t)host_seq; f[5] = (uint8_t)(host_seq >> 8);
    host_seq++;
    memcpy(f + 6, payload, len);
    uint16_t c = crc16(f + 2, 4 + len);
    f[6 + len] = (uint8_t)c; f[7 + len] = (uint8_t)(c >> 8);
    for (int i = 0; i < 8 + len; i++) { txq[txq_head] = f[i]; txq_head = (txq_head + 1) & 0xFFFF; }
}

/* The firmware's RX line carries, one byte per 160 cycles, the host's frames (txq, whole
 * frames: a frame once started is sent to its end) and otherwise a link-stress source
 * (--link-stress): generated HEARTBEAT frames, seeded noise, or the firmware's own output
 * looped back. Every byte put on the line is counted (bytes_fed). */
enum { SRC_NONE, SRC_HEARTBEATS, SRC_NOISE, SRC_LOOPBACK };
#define HB_FRAME_LEN (PFPA_HEADER_LEN + PFPA_HEARTBEAT_LEN + PFPA_CRC_LEN)
static struct {
    int kind;
    uint64_t left;                  /* frames (HEARTBEATS) or bytes (NOISE) still to send */
    uint64_t gap;                   /* cycles from one frame's (byte's) start to the next's */
    uint64_t next;                  /* the cycle from which the next one may start */
    uint32_t rng;                   /* xorshift32 state (NOISE) */
    uint8_t frame[HB_FRAME_LEN];
    int pos;                        /* next byte of frame; HB_FRAME_LEN: none in progress */
    uint64_t frames;                /* HEARTBEAT frames generated */
} burst = {.pos = HB_FRAME_LEN};
static uint64_t bytes_fed;
static int txq_frame_left;          /* bytes of the txq frame in progress */
static uint8_t lb[65536];           /* the firmware's output, for SRC_LOOPBACK */
static uint32_t lb_head, lb_tail;
static int lb_on, lb_stop;          /* looping back; stop at the next frame boundary */

static void make_heartbeat(uint8_t *f) {
    uint32_t ms = (uint32_t)(avr->cycle / HOST_PERIOD_CYCLES);
    f[0] = PFPA_SYNC0; f[1] = PFPA_SYNC1; f[2] = PFPA_MSG_HEARTBEAT; f[3] = PFPA_HEARTBEAT_LEN;
    f[4] = (uint8_t)host_seq; f[5] = (uint8_t)(host_seq >> 8);
    host_seq++;
    memcpy(f + 6, &ms, 4);
    uint16_t c = crc16(f + 2, 4 + PFPA_HEARTBEAT_LEN);
    f[10] = (uint8_t)c; f[11] = (uint8_t)(c >> 8);
}

static int next_line_byte(uint8_t *b) {
    if (txq_frame_left == 0 && txq_tail != txq_head && burst.pos == HB_FRAME_LEN)
        txq_frame_left = PFPA_HEADER_LEN + txq[(txq_tail + 3) & 0xFFFF] + PFPA_CRC_LEN;
    if (txq_frame_left > 0) {
        *b = txq[txq_tail];
        txq_tail = (txq_tail + 1) & 0xFFFF;
        txq_frame_left--;
        return 1;
    }
    if (burst.kind == SRC_HEARTBEATS && (burst.left || burst.pos < HB_FRAME_LEN)) {
        if (burst.pos == HB_FRAME_LEN) {
            if (avr->cycle < burst.next) return 0;
            make_heartbeat(burst.frame);
            burst.pos = 0;
            burst.left--;
            burst.frames++;
            burst.next = avr->cycle + burst.gap;
        }
        *b = burst.frame[burst.pos++];
        return 1;
    }
    if (burst.kind == SRC_NOISE && burst.left) {
        if (avr->cycle < burst.next) return 0;
        uint32_t x = burst.rng;
        x ^= x << 13; x ^= x >> 17; x ^= x << 5;
        burst.rng = x;
        *b = (uint8_t)x;
        burst.left--;
        burst.next = avr->cycle + burst.gap;
        return 1;
    }
    if (burst.kind == SRC_LOOPBACK && lb_tail != lb_head) {
        *b = lb[lb_tail];
        lb_tail = (lb_tail + 1) & 0xFFFF;
        return 1;
    }
    return 0;
}

/* simavr's UART takes a byte from its 64-byte input FIFO every byte time of its own
 * (somewhat slower than 160 cycles) and drops what arrives while the FIFO is full: it
 * says so with XOFF, and the feed waits for XON (a line at simavr's rate, no byte lost
 * before the firmware sees it). */
static int uart_xoff;
static void uart_xoff_irq(avr_irq_t *irq, uint32_t value, void *param) { (void)irq; (void)value; (void)param; uart_xoff = 1; }
static void uart_xon_irq(avr_irq_t *irq, uint32_t value, void *param) { (void)irq; (void)value; (void)param; uart_xoff = 0; }

static avr_cycle_count_t uart_feed_timer(avr_t *a, avr_cycle_count_t when, void *param) {
    (void)a; (void)param;
    uint8_t b;
    if (!uart_xoff && next_line_byte(&b)) {
        avr_raise_irq(uart_in, b);
        bytes_fed++;
    }
    return when + UART_BYTE_CYCLES;
}

/* firmware -> host decoding */
static struct {
    uint8_t buf[300];
    int n;
    uint32_t crc_errors, frames;
} rx;

static struct {
    int have_seq, have_tick;
    uint16_t last_seq;
    uint32_t last_tick;
    uint64_t seq_gaps, tick_gaps, telemetry;
    int monitor;                           /* count gaps only while monitoring */
} cont;

static pfpa_telemetry_t last_tel;
/* OPEN: each running frame's u against the square wave's level for its run_tick */
static struct { int on; uint32_t hold; float hi, lo; uint64_t n, wrong; } opn;
/* run_tick: 0 at the first running frame after START, then +1 per tick; STOPPED otherwise */
static struct { int in_run; uint32_t base; uint64_t first_bad, bad, bad_stopped, runs; } rtk;
static int n_hello, n_ack, n_error;
static pfpa_hello_t last_hello;
static pfpa_ack_t last_ack;
static pfpa_error_t last_error;
static int got_ack, got_error, got_ls;
static pfpa_link_status_t last_ls;
static int hello_expected;               /* an answer awaited */
static int hello_spare;                  /* requests whose answer may still come */
/* a HELLO after the awaited one: the answer to a repeated request, not a boot */
static int answered_extra(void) { if (hello_spare > 0) { hello_spare--; return 1; } return 0; }
static unsigned hello_unsolicited;       /* HELLOs nobody asked for: a boot */
static unsigned tick_resets;             /* telemetry whose tick went back: a boot */
static uint64_t hello_cycle;             /* when the last answered HELLO arrived */
static uint64_t error_cycle;             /* when the last ERROR frame arrived */
static double sim_s(void);
static unsigned n_unknown_type_errors;   /* ERROR UNKNOWN_TYPE frames (not trips) */
static unsigned n_rx_err_tel;

/* tracking statistics during the main run */
static struct { int on; double se2, emax; uint64_t n; double u_abs; uint64_t sat, overruns, fw_cycles_sum, fw_cycles_n; uint32_t fw_cycles_max; } trk;

static void on_frame(uint8_t type, uint16_t seq, const uint8_t *pl, uint8_t len) {
    rx.frames++;
    if (type == PFPA_MSG_HELLO) {                    /* a boot: counters restart */
        cont.have_seq = cont.have_tick = 0;
    }
    if (cont.have_seq && (uint16_t)(cont.last_seq + 1) != seq && cont.monitor)
        cont.seq_gaps += (uint16_t)(seq - cont.last_seq - 1);
    cont.last_seq = seq;
    cont.have_seq = 1;
    switch (type) {
    case PFPA_MSG_TELEMETRY:
        if (len != PFPA_TELEMETRY_LEN) { rx.crc_errors++; return; }
        if (cont.have_tick && ((pfpa_telemetry_t *)pl)->tick < cont.last_tick) tick_resets++;
        memcpy(&last_tel, pl, sizeof last_tel);
        if (last_tel.flags & PFPA_FLAG_RX_ERROR) n_rx_err_tel++;
        if (cont.have_tick && last_tel.tick != cont.last_tick + 1 && cont.monitor)
            cont.tick_gaps += last_tel.tick - cont.last_tick - 1;
        cont.last_tick = last_tel.tick;
        cont.have_tick = 1;
        if (last_tel.flags & PFPA_FLAG_RUNNING) {
            if (!rtk.in_run) { rtk.in_run = 1; rtk.runs++; rtk.first_bad += last_tel.run_tick != 0;
                               rtk.base = last_tel.tick - last_tel.run_tick; }
            else if (last_tel.tick - last_tel.run_tick != rtk.base) rtk.bad++;
        } else {
            rtk.in_run = 0;
            if (last_tel.run_tick != PFPA_RUN_TICK_STOPPED) rtk.bad_stopped++;
        }
        if (cont.monitor) cont.telemetry++;
        if (opn.on && (last_tel.flags & PFPA_FLAG_RUNNING)) {
            float want = ((last_tel.run_tick / opn.hold) & 1u) ? opn.lo : opn.hi;
            opn.n++;
            if (last_tel.u != want) opn.wrong++;
        }
        if (trk.on && (last_tel.flags & PFPA_FLAG_RUNNING)) {
            double e = last_tel.x - last_tel.xd;
            trk.se2 += e * e; trk.n++;
            if (fabs(e) > trk.emax) trk.emax = fabs(e);
            trk.u_abs += fabs(last_tel.u);
            if (last_tel.flags & PFPA_FLAG_U_SATURATED) trk.sat++;
            if (last_tel.isr_cycles >= 16000) trk.overruns++;
            else {
                trk.fw_cycles_sum += last_tel.isr_cycles;
                trk.fw_cycles_n++;
                if (last_tel.isr_cycles > trk.fw_cycles_max) trk.fw_cycles_max = last_tel.isr_cycles;
            }
        }
        break;
    case PFPA_MSG_HELLO:
        if (len == PFPA_HELLO_LEN) { memcpy(&last_hello, pl, len); n_hello++; }
        if (hello_expected) { hello_expected--; hello_cycle = avr->cycle; }
        else if (!answered_extra()) {
            hello_unsolicited++;
            if (verbose) fprintf(stderr, "  unsolicited HELLO at %.4f s, reset cause 0x%02x\n", sim_s(), last_hello.reset_cause);
        }
        break;
    case PFPA_MSG_LINK_STATUS:
        if (len == PFPA_LINK_STATUS_LEN) { memcpy(&last_ls, pl, len); got_ls = 1; }
        break;
    case PFPA_MSG_ACK:
        if (len == PFPA_ACK_LEN) { memcpy(&last_ack, pl, len); n_ack++; got_ack = 1; }
        if (verbose) fprintf(stderr, "  ACK type 0x%02x result %d field %d\n", last_ack.cmd_type, last_ack.result, last_ack.field);
        break;
    case PFPA_MSG_ERROR:
        if (len == PFPA_ERROR_LEN && pl[0] == PFPA_ERR_UNKNOWN_TYPE) n_unknown_type_errors++;
        else if (len == PFPA_ERROR_LEN) {       /* a trip */
            memcpy(&last_error, pl, len); n_error++; error_cycle = avr->cycle; got_error = 1;
        }
        if (verbose) fprintf(stderr, "  ERROR code %d detail %d tick %u (rx-error telemetry so far %u)\n", last_error.code, last_error.detail, last_error.tick, n_rx_err_tel);
        break;
    }
}

static void uart_out(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq; (void)param;
    if (lb_on) { lb[lb_head] = (uint8_t)value; lb_head = (lb_head + 1) & 0xFFFF; }
    if (rx.n < (int)sizeof rx.buf) rx.buf[rx.n++] = (uint8_t)value;
    for (;;) {
        int k = 0;
        while (k < rx.n && rx.buf[k] != PFPA_SYNC0) k++;
        if (k) { memmove(rx.buf, rx.buf + k, rx.n - k); rx.n -= k; }
        if (rx.n >= 2 && rx.buf[1] != PFPA_SYNC1) { memmove(rx.buf, rx.buf + 1, --rx.n); continue; }
        if (rx.n == 0 && lb_stop) { lb_on = 0; lb_stop = 0; }   /* whole frames looped back */
        if (rx.n < 6) return;
        int len = rx.buf[3];
        if (rx.n < 8 + len) return;
        uint16_t c = crc16(rx.buf + 2, 4 + len);
        if (c == (uint16_t)(rx.buf[6 + len] | (rx.buf[7 + len] << 8))) {
            on_frame(rx.buf[2], (uint16_t)(rx.buf[4] | (rx.buf[5] << 8)), rx.buf + 6, (uint8_t)len);
            memmove(rx.buf, rx.buf + 8 + len, rx.n - 8 - len);
            rx.n -= 8 + len;
        } else {
            rx.crc_errors++;
            memmove(rx.buf, rx.buf + 1, --rx.n);
        }
    }
}

/* ---------------------------------------------------------------- ISR timing --------- */
static double sim_s(void) { return (double)avr->cycle / F_CPU_HZ; }
typedef struct { uint64_t n, sum, max; } stat_t;
/* the run a control interrupt is timed in: idle/other, the main PIDSMC run, the SMC,
 * PID and PIDSMC-differences runs, a link-stress scenario's timed window */
enum { ISR_IDLE, ISR_PIDSMC, ISR_SMC, ISR_PID, ISR_PIDSMC_DIFF, ISR_STRESS, ISR_OPEN, ISR_BUCKETS };
static void stat_add(stat_t *s, uint64_t v) { s->n++; s->sum += v; if (v > s->max) s->max = v; }
static double stat_avg(const stat_t *s) { return s->n ? (double)s->sum / s->n : 0.0; }

static struct {
    uint64_t t1_start, pin_start, nested_start, nested_acc;
    int in_t1, nested_depth;
    int bucket;                        /* ISR_* below */
    stat_t net[ISR_BUCKETS], gross[ISR_BUCKETS], pin[ISR_BUCKETS];
    stat_t nested[ISR_BUCKETS];        /* nested interrupt cycles per control interrupt */
    stat_t period[ISR_BUCKETS];        /* cycles from one control interrupt's entry to the next */
} isr;

static uint64_t t1_entries;             /* control interrupts entered */
static void vec_t1(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq; (void)param;
    if (value) {
        if (isr.t1_start) stat_add(&isr.period[isr.bucket], avr->cycle - isr.t1_start);
        isr.t1_start = avr->cycle; isr.in_t1 = 1; isr.nested_acc = 0; t1_entries++;
    } else if (isr.in_t1) {
        uint64_t gross = avr->cycle - isr.t1_start;
        isr.in_t1 = 0;
        stat_add(&isr.gross[isr.bucket], gross);
        stat_add(&isr.net[isr.bucket], gross - isr.nested_acc);
        stat_add(&isr.nested[isr.bucket], isr.nested_acc);
    }
}

static void vec_nested(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq; (void)param;
    if (!isr.in_t1) return;
    if (value) { if (isr.nested_depth++ == 0) isr.nested_start = avr->cycle; }
    else if (isr.nested_depth > 0 && --isr.nested_depth == 0) isr.nested_acc += avr->cycle - isr.nested_start;
}

static uint64_t pa1_start;
static stat_t pa1[ISR_BUCKETS];
static void pin_a1(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq; (void)param;
    if (value) pa1_start = avr->cycle;
    else if (pa1_start) stat_add(&pa1[isr.bucket], avr->cycle - pa1_start);
}

static void pin_a0(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq; (void)param;
    if (value) isr.pin_start = avr->cycle;
    else if (isr.pin_start) stat_add(&isr.pin[isr.bucket], avr->cycle - isr.pin_start);
}

/* Optional PC-sampling profile of the control interrupt (PFPA_SIM_PROFILE=file): every
 * PROF_PERIOD cycles, while the Timer1 interrupt of the main PIDSMC run executes outside
 * nested interrupts, count the program counter. For tuning only; not in the report. */
#define PROF_PERIOD 11
static uint32_t *prof_hist;
static avr_cycle_count_t prof_timer(avr_t *a, avr_cycle_count_t when, void *param) {
    (void)param;
    if (isr.in_t1 && isr.nested_depth == 0 && (isr.bucket == ISR_PIDSMC || isr.bucket == ISR_STRESS)) prof_hist[a->pc >> 1]++;
    return when + PROF_PERIOD;
}

/* ---------------------------------------------------------------- checks ------------- */
#define MAX_CHECKS 64
static struct { char name[64]; int ok; char detail[160]; } checks[MAX_CHECKS];
static int n_checks, n_failed;

static void check(const char *name, int ok, const char *fmt, ...) __attribute__((format(printf, 3, 4)));
#include <stdarg.h>
static void check(const char *name, int ok, const char *fmt, ...) {
    if (n_checks >= MAX_CHECKS) return;
    snprintf(checks[n_checks].name, sizeof checks[n_checks].name, "%s", name);
    checks[n_checks].ok = ok;
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(checks[n_checks].detail, sizeof checks[n_checks].detail, fmt, ap);
    va_end(ap);
    fprintf(stderr, "[%s] %s: %s\n", ok ? "PASS" : "FAIL", name, checks[n_checks].detail);
    if (!ok) n_failed++;
    n_checks++;
}

/* The checks as the report's last members, and the closing brace. */
static void write_checks(FILE *o) {
    fprintf(o, "  \"checks\": {\n");
    for (int i = 0; i < n_checks; i++)
        fprintf(o, "    \"%s\": {\"ok\": %s, \"detail\": \"%s\"}%s\n", checks[i].name,
                checks[i].ok ? "true" : "false", checks[i].detail, i + 1 < n_checks ? "," : "");
    fprintf(o, "  },\n  \"all_passed\": %s\n}\n", n_failed ? "false" : "true");
}

/* ---------------------------------------------------------------- host script -------- */


static double run_seconds = 12.0;
static double rail_trip_ms[2];        /* code 0, code 1023: forcing to the ERROR frame */
static double traj_freq;              /* --traj-freq: the reference frequency [Hz] (0: default) */
static int hb_on;
static uint64_t hb_last_cycle;
static uint64_t last_host_frame_cycle;

static void send_params(const pfpa_set_params_t *p) {
    host_send(PFPA_MSG_SET_PARAMS, p, sizeof *p);
    last_host_frame_cycle = avr->cycle;
}
static void send_empty(uint8_t type) { host_send(type, NULL, 0); last_host_frame_cycle = avr->cycle; }
/* START, from rest on the reference when stopped (plant_hold_at_reference) */
static void settle_ticks(double s);
static void send_start(void) {
    if (!(last_tel.flags & PFPA_FLAG_RUNNING)) {
        plant_hold_at_reference();
        settle_ticks(0.003);            /* the firmware samples the held plant first */
    }
    send_empty(PFPA_MSG_START);
}

/* run the simulation until cond() or timeout (seconds of simulated time) */
static int running_flag(void) { return (last_tel.flags & PFPA_FLAG_RUNNING) != 0; }

static int fake_hb;                     /* send frames that are no heartbeat instead */
static avr_cycle_count_t host_timer(avr_t *a, avr_cycle_count_t when, void *param) {
    (void)a; (void)param;
    if (hb_on && avr->cycle - hb_last_cycle >= 50 * HOST_PERIOD_CYCLES) {
        uint32_t ms = (uint32_t)(avr->cycle / HOST_PERIOD_CYCLES);
        host_send(PFPA_MSG_HEARTBEAT, &ms, 4);
        hb_last_cycle = avr->cycle;
        last_host_frame_cycle = avr->cycle;
    }
    if (fake_hb && avr->cycle - hb_last_cycle >= 10 * HOST_PERIOD_CYCLES) {
        /* every 10 ms, CRC-valid frames that must not count as heartbeats: the firmware's
         * own telemetry echoed back (a looped-back adapter), an unknown type, a fw->host
         * type, and a HEARTBEAT of the wrong length */
        uint32_t ms = (uint32_t)(avr->cycle / HOST_PERIOD_CYCLES);
        host_send(PFPA_MSG_TELEMETRY, &last_tel, sizeof last_tel);
        host_send(0x10, &ms, 4);
        host_send(PFPA_MSG_ACK, &last_ack, sizeof last_ack);
        host_send(PFPA_MSG_HEARTBEAT, &ms, 3);
        hb_last_cycle = avr->cycle;
    }
    return when + HOST_PERIOD_CYCLES;
}

static int sim_until(double timeout_s, int (*cond)(void)) {
    double end = sim_s() + timeout_s;
    while (sim_s() < end) {
        for (int i = 0; i < 2000; i++) {
            int state = avr_run(avr);
            if (state == cpu_Done || state == cpu_Crashed) {
                fprintf(stderr, "simavr: cpu stopped (state %d) at %.4f s\n", state, sim_s());
                return -1;
            }
        }
        if (cond && cond()) return 1;
    }
    return 0;
}

static int c_ack(void) { return got_ack; }
static int c_error(void) { return got_error; }
static int c_hello(void) { return n_hello > 0; }
static int hello_target;
static int c_hello_n(void) { return n_hello >= hello_target; }
static int c_not_running(void) { return !running_flag() && cont.have_tick; }

static int expect_ack(uint8_t type, int result, int field, const char *name) {
    got_ack = 0;
    int r = sim_until(0.05, c_ack);
    int ok = r == 1 && last_ack.cmd_type == type && last_ack.result == result &&
             (field < 0 || last_ack.field == field);
    check(name, ok, "ack type 0x%02x result %d field %d (expected result %d field %d)",
          last_ack.cmd_type, r == 1 ? last_ack.result : -1, last_ack.field, result, field);
    return ok;
}

static void set_float_field(pfpa_set_params_t *p, int index, float v) {
    memcpy((uint8_t *)p + PFPA_SP_N_U8 + 4 * (index - PFPA_SP_FIRST_FLOAT), &v, 4);
}

static uint16_t vent_counts(void) {
    return (uint16_t)(P.valve_null * PFPA_PWM_TOP - P.valve_span * PFPA_PWM_TOP + 0.5);
}

static void settle_ticks(double s) { sim_until(s, NULL); }

/* ---------------------------------------------------------------- link stress -------- */
/* --link-stress: the firmware under overload (issue 12). Each scenario puts a source on
 * the RX line, then asks for HELLO and LINK_STATUS, and checks: no reset (no unsolicited
 * HELLO, the telemetry tick never goes back), 1000 +/- 1 control interrupts in every
 * simulated second, the valve vented wherever the heartbeat tripped, every byte put on
 * the line counted by the firmware (received, or dropped on RX overflow), a HELLO_REQ
 * (sent every 2 ms from the end of the source, as a host asks again) answered within 10 ms
 * of the end, and telemetry without a gap from 10 ms after the end on (for 50 ms). */
static int c_ls(void) { return got_ls; }
static int c_hello_answered(void) { return hello_expected == 0; }
static int c_burst_done(void) {
    return (burst.kind == SRC_HEARTBEATS || burst.kind == SRC_NOISE)
               ? burst.left == 0 && burst.pos == HB_FRAME_LEN : !lb_on;
}

static int link_status(void) {
    got_ls = 0;
    send_empty(PFPA_MSG_LINK_STATUS_REQ);
    return sim_until(0.05, c_ls) == 1;
}

typedef struct {
    const char *name;
    int running;                    /* PIDSMC running at the start */
    int ok_counted, ok_ticks, ok_reset, ok_hello, ok_resume, ok_valve;
    double seconds, hello_ms;
    uint64_t fed, t1_min, t1_max;
    uint32_t overflow, flushed, discarded, crc, unknown, tx_dropped, rx_frames;
    int hb_trip, still_running, overrun;
    int finite;                     /* the source ends by itself (NOISE of a set length) */
    int src;                        /* SRC_*: armed once the counters are read */
    stat_t gross, net, nested, period;  /* the control interrupt in the timed window */
    uint64_t src_left;              /* frames (HEARTBEATS) or bytes (NOISE) */
    uint32_t src_seed;
} stress_t;

static FILE *stress_json;
static int stress_first = 1;

static void stress_report(const stress_t *r) {
    fprintf(stress_json, "%s    \"%s\": {\"running\": %d, \"seconds\": %.3f, \"bytes_fed\": %llu, "
            "\"ticks_per_s_min\": %llu, \"ticks_per_s_max\": %llu, \"rx_overflow_bytes\": %u, \"rx_flushed_bytes\": %u, "
            "\"rx_discarded_bytes\": %u, \"crc_errors\": %u, \"unknown_type_frames\": %u, "
            "\"tx_dropped_frames\": %u, \"rx_frames\": %u, \"hb_trip\": %d, \"still_running\": %d, "
            "\"overrun\": %d, \"hello_ms\": %.2f, \"all_counted\": %d, \"no_reset\": %d, "
            "\"valve_safe\": %d, \"resumed\": %d, \"isr_net_avg_cycles\": %.1f, \"isr_net_max_cycles\": %llu, "
            "\"isr_gross_avg_cycles\": %.1f, \"isr_gross_max_cycles\": %llu, \"isr_nested_avg_cycles\": %.1f, "
            "\"isr_nested_max_cycles\": %llu, \"isr_period_max_cycles\": %llu}",
            stress_first ? "" : ",\n", r->name, r->running, r->seconds, (unsigned long long)r->fed,
            (unsigned long long)r->t1_min, (unsigned long long)r->t1_max, r->overflow, r->flushed,
            r->discarded, r->crc, r->unknown, r->tx_dropped, r->rx_frames, r->hb_trip,
            r->still_running, r->overrun, r->hello_ms, r->ok_counted, r->ok_reset, r->ok_valve,
            r->ok_resume, stat_avg(&r->net), (unsigned long long)r->net.max, stat_avg(&r->gross),
            (unsigned long long)r->gross.max, stat_avg(&r->nested), (unsigned long long)r->nested.max,
            (unsigned long long)r->period.max);
    stress_first = 0;
}

/* Run one source for `seconds` (or until it has sent everything) and check it. */
static void stress_scenario(stress_t *r, double seconds) {
    pfpa_link_status_t s0;
    int have0 = link_status();
    if (verbose) fprintf(stderr, "  [%s] start at %.4f s: link status %d\n", r->name, sim_s(), have0);
    s0 = last_ls;
    uint64_t fed0 = bytes_fed;
    burst.kind = r->src;                    /* the source, from now on */
    burst.left = r->src_left;
    burst.gap = 0;
    burst.next = 0;
    burst.rng = r->src_seed;
    if (r->src == SRC_LOOPBACK) { lb_head = lb_tail = 0; lb_on = 1; }
    unsigned boots0 = hello_unsolicited + tick_resets;
    int n_err0 = n_error;
    got_error = 0;
    r->t1_min = UINT64_MAX;
    r->t1_max = 0;
    double t0 = sim_s();
    memset(&isr.gross[ISR_STRESS], 0, sizeof isr.gross[ISR_STRESS]);
    memset(&isr.net[ISR_STRESS], 0, sizeof isr.net[ISR_STRESS]);
    memset(&isr.nested[ISR_STRESS], 0, sizeof isr.nested[ISR_STRESS]);
    memset(&isr.period[ISR_STRESS], 0, sizeof isr.period[ISR_STRESS]);
    isr.bucket = ISR_STRESS;
    int whole = (int)(seconds + 1e-9);
    for (int k = 0; k < whole; k++) {        /* whole simulated seconds of interrupts */
        uint64_t e0 = t1_entries;
        sim_until(1.0, NULL);
        uint64_t n = t1_entries - e0;
        if (n < r->t1_min) r->t1_min = n;
        if (n > r->t1_max) r->t1_max = n;
    }
    if (seconds > whole) sim_until(seconds - whole, NULL);
    isr.bucket = ISR_IDLE;
    r->gross = isr.gross[ISR_STRESS];
    r->net = isr.net[ISR_STRESS];
    r->nested = isr.nested[ISR_STRESS];
    r->period = isr.period[ISR_STRESS];
    if (burst.kind == SRC_LOOPBACK) lb_stop = 1;
    else if (!r->finite) burst.left = 0;
    sim_until(0.05, c_burst_done);
    r->seconds = sim_s() - t0;
    burst.kind = SRC_NONE;
    /* a host asks again every 2 ms (a request can be lost while the RX buffer is full) */
    uint64_t c_end = avr->cycle;
    int answered = 0;
    int asked = 0;
    for (int k = 0; k < 25 && !answered; k++) {
        hello_expected = 1;
        send_empty(PFPA_MSG_HELLO_REQ);
        asked++;
        answered = sim_until(0.002, c_hello_answered) == 1;
    }
    hello_spare = asked - answered;     /* repeated requests may be answered later */
    r->hello_ms = (double)(hello_cycle - c_end) / 16000.0;
    r->ok_hello = answered && r->hello_ms <= 10.0;
    hello_expected = 0;
    /* telemetry resumes within 10 ms of the end: no gap from then on, for 50 ms */
    double left = 0.010 - (double)(avr->cycle - c_end) / 16e6;
    if (left > 0) settle_ticks(left);
    cont.have_seq = cont.have_tick = 0;
    cont.monitor = 1;
    cont.seq_gaps = cont.tick_gaps = cont.telemetry = 0;
    settle_ticks(0.05);
    r->ok_resume = cont.seq_gaps == 0 && cont.tick_gaps == 0 && cont.telemetry >= 48;
    cont.monitor = 0;
    /* no heartbeat in flight while the counters are compared with the bytes fed */
    int hb_was = hb_on;
    hb_on = 0;
    settle_ticks(0.002);
    int have = link_status();
    hb_on = hb_was;
    if (verbose) fprintf(stderr, "  [%s] at %.4f s: link status %d: fed %llu rx %u ovf %u frame %u disc %u pend %u\n", r->name, sim_s(), have,
                         (unsigned long long)bytes_fed, last_ls.rx_bytes, last_ls.rx_overflow_bytes, last_ls.rx_frame_bytes, last_ls.rx_discarded_bytes, last_ls.rx_pending_bytes);
    const pfpa_link_status_t *s = &last_ls;
    r->fed = bytes_fed - fed0;
    r->overflow = s->rx_overflow_bytes - s0.rx_overflow_bytes;
    r->flushed = s->rx_flushed_bytes - s0.rx_flushed_bytes;
    r->discarded = s->rx_discarded_bytes - s0.rx_discarded_bytes;
    r->crc = s->crc_errors - s0.crc_errors;
    r->unknown = s->unknown_type_frames - s0.unknown_type_frames;
    r->tx_dropped = s->tx_dropped_frames - s0.tx_dropped_frames;
    r->rx_frames = s->rx_frames - s0.rx_frames;
    /* every byte on the line since boot: received by the decoder or dropped on overflow,
     * and every received byte: in a frame, discarded, or pending */
    r->ok_counted = have && bytes_fed == (uint64_t)s->rx_bytes + s->rx_overflow_bytes + s->rx_flushed_bytes &&
                    s->rx_bytes == s->rx_frame_bytes + s->rx_discarded_bytes + s->rx_pending_bytes;
    r->ok_ticks = r->t1_min >= 999 && r->t1_max <= 1001;
    r->ok_reset = hello_unsolicited + tick_resets == boots0;
    r->hb_trip = 0;
    for (int i = n_err0; i < n_error; i++) {}
    r->hb_trip = got_error && last_error.code == PFPA_ERR_HB_TIMEOUT;
    r->still_running = running_flag();
    r->overrun = (last_tel.flags & PFPA_FLAG_OVERRUN) != 0;
    r->ok_valve = r->still_running || ocr4a() == vent_counts();
    char name[64];
    snprintf(name, sizeof name, "stress_%s", r->name);
    check(name, r->ok_counted && r->ok_ticks && r->ok_reset && r->ok_hello && r->ok_resume &&
          r->ok_valve && !r->overrun,
          "%.2f s, %llu B fed, %u dropped on overflow, %u flushed, %u discarded, %u CRC err, %u foreign, "
          "ticks/s %llu..%llu, HELLO %.1f ms, hb trip %d, running %d, counted %d, resumed %d",
          r->seconds, (unsigned long long)r->fed, r->overflow, r->flushed, r->discarded, r->crc, r->unknown,
          (unsigned long long)r->t1_min, (unsigned long long)r->t1_max, r->hello_ms, r->hb_trip,
          r->still_running, r->ok_counted, r->ok_resume);
    stress_report(r);
}

static void stress_start_run(void) {
    if (!running_flag()) {
        hb_on = 1;
        hb_last_cycle = avr->cycle;
        send_start();
        expect_ack(PFPA_MSG_START, PFPA_ACK_OK, -1, "stress_start");
        settle_ticks(0.2);
    }
}

static void stress_stop(void) {
    send_empty(PFPA_MSG_STOP);
    settle_ticks(0.02);
    hb_on = 0;
}

/* The highest rate of `kind` (B/s) handled while PIDSMC runs with nothing dropped: no
 * RX overflow, no TX drop, no decoder loss (noise: every byte only discarded). */
static double stress_rate_sweep(int kind, FILE *js, const char *name) {
    double best = 0.0;
    fprintf(js, ",\n    \"%s\": [", name);
    static const double rates[] = {5e3, 7.5e3, 10e3, 12.5e3, 15e3, 17.5e3, 20e3, 25e3, 30e3,
                                   50e3, 75e3, 100e3};   /* B/s (the line: 100 kB/s) */
    for (int i = 1; i <= (int)(sizeof rates / sizeof rates[0]); i++) {
        double rate = rates[i - 1];
        stress_start_run();
        link_status();
        pfpa_link_status_t s0 = last_ls;
        uint64_t frames0 = burst.frames;
        burst.kind = kind;
        burst.rng = 0x12345u + (uint32_t)i;
        burst.left = UINT64_MAX / 2;
        double unit = kind == SRC_HEARTBEATS ? HB_FRAME_LEN : 1.0;
        burst.gap = (uint64_t)(unit * 16e6 / rate + 0.5);
        if (burst.gap < (uint64_t)(unit * UART_BYTE_CYCLES)) burst.gap = (uint64_t)(unit * UART_BYTE_CYCLES);
        burst.next = avr->cycle;
        settle_ticks(0.5);
        burst.left = 0;
        sim_until(0.01, c_burst_done);
        burst.kind = SRC_NONE;
        settle_ticks(0.02);
        link_status();
        uint32_t ovf = last_ls.rx_overflow_bytes - s0.rx_overflow_bytes;
        uint32_t txd = last_ls.tx_dropped_frames - s0.tx_dropped_frames;
        uint64_t sent = burst.frames - frames0;
        uint32_t got = last_ls.rx_frames - s0.rx_frames;
        /* HEARTBEATS: each generated frame decoded (plus the host's own and the status
         * request); NOISE: no overflow */
        int clean = ovf == 0 && txd == 0 && (kind != SRC_HEARTBEATS || got >= sent) && running_flag();
        fprintf(js, "%s{\"rate_Bps\": %.0f, \"loop_max_ms\": %u, \"rx_overflow_bytes\": %u, \"tx_dropped_frames\": %u, "
                "\"frames_sent\": %llu, \"frames_decoded\": %u, \"running\": %d}", i > 1 ? ", " : "",
                rate, last_ls.loop_max_ms, ovf, txd, (unsigned long long)sent, got, running_flag());
        if (clean && rate > best) best = rate;
        if (!running_flag()) stress_start_run();
    }
    fprintf(js, "]");
    return best;
}

static int link_stress(const char *path) {
    stress_json = fopen(path, "w");
    if (!stress_json) { perror(path); return 2; }
    fprintf(stress_json, "{\n  \"scenarios\": {\n");
    hello_unsolicited = 0;          /* the boot HELLO */
    stress_t r;

    /* 1. stopped: 2 s of back-to-back HEARTBEAT frames at line rate */
    memset(&r, 0, sizeof r); r.name = "heartbeats_stopped";
    r.src = SRC_HEARTBEATS; r.src_left = UINT64_MAX / 2;
    stress_scenario(&r, 2.0);

    /* 2. running (a fresh run each: latched flags cleared): the same */
    stress_start_run();
    memset(&r, 0, sizeof r); r.name = "heartbeats_running"; r.running = 1;
    r.src = SRC_HEARTBEATS; r.src_left = UINT64_MAX / 2;
    stress_scenario(&r, 2.0);
    stress_stop();

    /* 3. running: 10,000 seeded random bytes at line rate (0.11 s; the host's heartbeats
     * go on), in a 1 s window */
    stress_start_run();
    memset(&r, 0, sizeof r); r.name = "noise_running"; r.running = 1;
    r.src = SRC_NOISE; r.src_left = 10000; r.src_seed = 12; r.finite = 1;
    stress_scenario(&r, 1.0);
    stress_stop();

    /* 4. running: the firmware's own output looped back for 2 s, no host heartbeat: the
     * echoed frames keep no run alive (HB_TIMEOUT after hb_timeout) */
    stress_start_run();
    hb_on = 0;
    memset(&r, 0, sizeof r); r.name = "loopback_running"; r.running = 1;
    r.src = SRC_LOOPBACK;
    uint64_t c_lb = avr->cycle;
    uint64_t hb_cycle = last_host_frame_cycle;
    stress_scenario(&r, 2.0);
    double lb_hb_ms = (double)(error_cycle - (hb_cycle > c_lb ? hb_cycle : c_lb)) / 16000.0;
    check("loopback_trips_heartbeat", r.hb_trip && !r.still_running && r.ok_valve &&
          r.unknown > 1000, "HB_TIMEOUT %d, %.1f ms after the last host frame, %u echoed "
          "frames counted as foreign", r.hb_trip, lb_hb_ms, r.unknown);
    stress_stop();
    fprintf(stress_json, "\n  }");

    /* 5. the highest sustained rate handled without drops while PIDSMC runs */
    double hb_rate = stress_rate_sweep(SRC_HEARTBEATS, stress_json, "sweep_heartbeats");
    double noise_rate = stress_rate_sweep(SRC_NOISE, stress_json, "sweep_noise");
    stress_stop();
    fprintf(stress_json, ",\n  \"max_clean_heartbeat_rate_Bps\": %.0f,\n  \"max_clean_noise_rate_Bps\": %.0f",
            hb_rate, noise_rate);
    fprintf(stress_json, ",\n  \"loopback_hb_trip_ms\": %.2f", lb_hb_ms);
    fprintf(stress_json, ",\n");
    write_checks(stress_json);
    fclose(stress_json);
    fprintf(stderr, "%d checks, %d failed; link-stress report in %s\n", n_checks, n_failed, path);
    return n_failed ? 1 : 0;
}

/* ---------------------------------------------------------------- main --------------- */
int main(int argc, char **argv) {
    const char *elf = "build/pfpa_rig.elf", *report = "build/report.json", *size_json = NULL;
    const char *stress_path = NULL;     /* --link-stress F: the overload scenarios only */
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--elf") && i + 1 < argc) elf = argv[++i];
        else if (!strcmp(argv[i], "--seconds") && i + 1 < argc) run_seconds = atof(argv[++i]);
        else if (!strcmp(argv[i], "--report") && i + 1 < argc) report = argv[++i];
        else if (!strcmp(argv[i], "--size-json") && i + 1 < argc) size_json = argv[++i];
        else if (!strcmp(argv[i], "--traj-freq") && i + 1 < argc) traj_freq = atof(argv[++i]);
        else if (!strcmp(argv[i], "--verbose")) verbose = 1;
        else if (!strcmp(argv[i], "--link-stress") && i + 1 < argc) stress_path = argv[++i];
        else { fprintf(stderr, "usage: %s --elf F [--seconds S] [--report F] [--size-json F] [--traj-freq HZ]\n", argv[0]); return 2; }
    }
    elf_firmware_t fw;
    memset(&fw, 0, sizeof fw);
    if (elf_read_firmware(elf, &fw)) { fprintf(stderr, "cannot read %s\n", elf); return 2; }
    avr = avr_make_mcu_by_name("atmega2560");
    if (!avr) { fprintf(stderr, "no atmega2560 in this simavr\n"); return 2; }
    avr_init(avr);
    avr->log = 0;
    avr_load_firmware(avr, &fw);
    avr->frequency = F_CPU_HZ;
    avr->vcc = avr->avcc = avr->aref = 5000;

    uint32_t f = 0;
    avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &f);
    f &= ~AVR_UART_FLAG_STDIO;
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &f);
    uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), uart_out, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF), uart_xoff_irq, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON), uart_xon_irq, NULL);
    adc_irq[0] = avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0);
    adc_irq[1] = avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC1);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_OUT_TRIGGER), adc_trigger, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('A'), 0), pin_a0, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('A'), 1), pin_a1, NULL);
    avr_irq_t *vi = avr_get_interrupt_irq(avr, VEC_TIMER1_COMPA);
    if (!vi) { fprintf(stderr, "no TIMER1_COMPA vector irq\n"); return 2; }
    avr_irq_register_notify(vi + AVR_INT_IRQ_RUNNING, vec_t1, NULL);
    int nested_vecs[] = {VEC_USART0_RX, VEC_USART0_UDRE, VEC_ADC, 23 /* TIMER0_OVF */};
    for (unsigned i = 0; i < sizeof nested_vecs / sizeof nested_vecs[0]; i++) {
        avr_irq_t *ni = avr_get_interrupt_irq(avr, (uint8_t)nested_vecs[i]);
        if (ni) avr_irq_register_notify(ni + AVR_INT_IRQ_RUNNING, vec_nested, NULL);
    }

    default_params(&P);
    if (traj_freq > 0.0) P.traj_freq = (float)traj_freq;   /* else the protocol default */
    P.controller = PFPA_CTRL_PIDSMC;
    if (getenv("PFPA_SIM_CONTROLLER")) P.controller = (uint8_t)atoi(getenv("PFPA_SIM_CONTROLLER"));
    /* another estimator than the protocol default (0: the differences), for comparisons */
    if (getenv("PFPA_SIM_ESTIMATOR")) P.estimator = (uint8_t)atoi(getenv("PFPA_SIM_ESTIMATOR"));
    plant.x = 0.0; plant.v = 0.0; plant.p = P.p_atm;
    sensors_to_adc();
    avr_cycle_timer_register(avr, PLANT_DT_CYCLES, plant_timer, NULL);
    avr_cycle_timer_register(avr, UART_BYTE_CYCLES, uart_feed_timer, NULL);
    avr_cycle_timer_register(avr, HOST_PERIOD_CYCLES, host_timer, NULL);
    const char *prof_file = getenv("PFPA_SIM_PROFILE");
    if (prof_file) {
        prof_hist = calloc(128 * 1024, sizeof *prof_hist);
        avr_cycle_timer_register(avr, PROF_PERIOD, prof_timer, NULL);
    }

    /* 1. boot: HELLO, valve at vent, not running */
    uint64_t boot0 = avr->cycle;
    int r = sim_until(0.5, c_hello);
    double boot_ms = (double)(avr->cycle - boot0) / 16000.0;
    check("boot_hello", r == 1 && last_hello.protocol_version == PFPA_PROTOCOL_VERSION &&
          last_hello.set_params_len == PFPA_SET_PARAMS_LEN && last_hello.baud == PFPA_BAUD,
          "hello seen=%d after %.1f ms, proto=%d set_params_len=%d baud=%u", r, boot_ms, last_hello.protocol_version,
          last_hello.set_params_len, last_hello.baud);
    settle_ticks(0.02);
    check("boot_valve_safe", ocr4a() == vent_counts() && (last_tel.flags & PFPA_FLAG_SAFE_VALVE) &&
          !(last_tel.flags & PFPA_FLAG_RUNNING) && !(last_tel.flags & PFPA_FLAG_PARAMS_OK),
          "OCR4A=%u (vent %u) flags=0x%04x", ocr4a(), vent_counts(), last_tel.flags);
    double p_seen = last_tel.p, x_seen = last_tel.x;
    check("sensor_scaling", fabs(p_seen - plant.p) < 1500.0 && fabs(x_seen - plant.x) < 1e-4,
          "P telemetry %.0f Pa vs plant %.0f Pa; x %.6f vs %.6f m", p_seen, plant.p, x_seen, plant.x);

    /* 2. START without parameters is refused */
    send_empty(PFPA_MSG_START);
    expect_ack(PFPA_MSG_START, PFPA_ACK_NO_PARAMS, -1, "start_without_params_rejected");

    /* 3. parameter rejection: NaN, inf, out of range, inconsistent; then a good set */
    pfpa_set_params_t bad;
    bad = P; set_float_field(&bad, PFPA_SP_LAM, NAN); send_params(&bad);
    expect_ack(PFPA_MSG_SET_PARAMS, PFPA_ACK_NOT_FINITE, PFPA_SP_LAM, "reject_nan");
    bad = P; set_float_field(&bad, PFPA_SP_P_MAX, INFINITY); send_params(&bad);
    expect_ack(PFPA_MSG_SET_PARAMS, PFPA_ACK_NOT_FINITE, PFPA_SP_P_MAX, "reject_inf");
    bad = P; set_float_field(&bad, PFPA_SP_MASS, -0.05f); send_params(&bad);
    expect_ack(PFPA_MSG_SET_PARAMS, PFPA_ACK_OUT_OF_RANGE, PFPA_SP_MASS, "reject_out_of_range");
    bad = P; bad.controller = 7; send_params(&bad);
    expect_ack(PFPA_MSG_SET_PARAMS, PFPA_ACK_OUT_OF_RANGE, PFPA_SP_CONTROLLER, "reject_bad_controller");
    bad = P; bad.x_min = 0.03f; bad.x_max = 0.02f; send_params(&bad);
    expect_ack(PFPA_MSG_SET_PARAMS, PFPA_ACK_INCONSISTENT, PFPA_SP_X_MAX, "reject_inconsistent");
    bad = P; bad.est_k3 = 0.0f; send_params(&bad);   /* an estimator pole on z = 1 */
    expect_ack(PFPA_MSG_SET_PARAMS, PFPA_ACK_INCONSISTENT, PFPA_SP_EST_K3, "reject_unstable_estimator");
    send_params(&P);
    uint64_t c0 = avr->cycle;
    expect_ack(PFPA_MSG_SET_PARAMS, PFPA_ACK_OK, PFPA_NO_FIELD, "accept_params");
    double load_ms = (double)(avr->cycle - c0) / 16000.0;
    settle_ticks(0.03);     /* telemetry queued during the load comes out after the ACK */
    check("params_ok_flag", (last_tel.flags & PFPA_FLAG_PARAMS_OK) && fabs(last_tel.xd - P.traj_offset) < 1e-7,
          "flags=0x%04x xd(stopped)=%.6f offset=%.6f load %.1f ms", last_tel.flags, last_tel.xd, P.traj_offset, load_ms);
    /* a rejected set leaves the previous one active: the stopped telemetry reports the
     * active set's trajectory offset */
    bad = P; bad.traj_offset = 0.015f; set_float_field(&bad, PFPA_SP_ETA, INFINITY); send_params(&bad);
    expect_ack(PFPA_MSG_SET_PARAMS, PFPA_ACK_NOT_FINITE, PFPA_SP_ETA, "reject_keeps_previous_ack");
    settle_ticks(0.03);
    check("reject_keeps_previous", fabs(last_tel.xd - P.traj_offset) < 1e-7,
          "xd(stopped)=%.6f, accepted offset %.6f, rejected offset 0.015", last_tel.xd, P.traj_offset);

    if (stress_path) return link_stress(stress_path);

    /* 4. the main run: PIDSMC for run_seconds, heartbeats every 50 ms */
    hb_on = 1;
    hb_last_cycle = avr->cycle;
    send_start();
    expect_ack(PFPA_MSG_START, PFPA_ACK_OK, -1, "start_ok");
    settle_ticks(0.003);
    send_params(&P);
    expect_ack(PFPA_MSG_SET_PARAMS, PFPA_ACK_BUSY, -1, "params_while_running_busy");
    send_empty(PFPA_MSG_START);     /* the run goes on (run_tick_counts: no restart) */
    expect_ack(PFPA_MSG_START, PFPA_ACK_BUSY, -1, "start_while_running_busy");
    cont.monitor = 1;
    cont.seq_gaps = cont.tick_gaps = cont.telemetry = 0;
    uint32_t crc0 = rx.crc_errors;
    isr.bucket = ISR_PIDSMC;
    trk.on = 1;
    uint32_t tick0 = last_tel.tick;
    r = sim_until(run_seconds, c_not_running);
    isr.bucket = ISR_IDLE;
    trk.on = 0;
    uint32_t ticks_run = last_tel.tick - tick0;
    check("run_no_trip", r == 0 && running_flag(), "running for %.3f s (flags 0x%04x, last error %d)",
          ticks_run / 1000.0, last_tel.flags, n_error ? last_error.code : 0);
    check("telemetry_every_tick", cont.tick_gaps == 0 && cont.seq_gaps == 0 &&
          rx.crc_errors == crc0 && cont.telemetry + 2 >= ticks_run && ticks_run >= 10000,
          "%llu telemetry frames, %llu tick gaps, %llu seq gaps, %u CRC errors",
          (unsigned long long)cont.telemetry, (unsigned long long)cont.tick_gaps,
          (unsigned long long)cont.seq_gaps, rx.crc_errors - crc0);
    double avg = stat_avg(&isr.net[ISR_PIDSMC]);
    check("isr_avg_budget", isr.net[ISR_PIDSMC].n > 1000 && avg <= 0.55 * 16000,
          "PIDSMC tick avg %.0f cycles (%.1f%% of 16000) over %llu ticks", avg, avg / 160.0,
          (unsigned long long)isr.net[ISR_PIDSMC].n);
    check("isr_max_budget", isr.net[ISR_PIDSMC].max <= 0.7 * 16000, "PIDSMC tick max %llu cycles (%.1f%%)",
          (unsigned long long)isr.net[ISR_PIDSMC].max, isr.net[ISR_PIDSMC].max / 160.0);
    check("no_overrun", !(last_tel.flags & PFPA_FLAG_OVERRUN), "flags 0x%04x", last_tel.flags);
    uint64_t tel_main = cont.telemetry, seq_gaps_main = cont.seq_gaps + cont.tick_gaps;

    /* 5. heartbeat timeout: the heartbeats stop, only frames that are no heartbeat keep
     * coming (fake_hb); expect a stop with vent 250 ms after the last real one */
    hb_on = 0;
    fake_hb = 1;
    uint64_t last_frame = last_host_frame_cycle;
    got_error = 0;
    r = sim_until(1.0, c_error);
    double hb_ms = (double)(avr->cycle - last_frame) / 16000.0;
    fake_hb = 0;
    settle_ticks(0.003);
    check("heartbeat_timeout", r == 1 && last_error.code == PFPA_ERR_HB_TIMEOUT && hb_ms > 240 && hb_ms < 265 &&
          (last_tel.flags & PFPA_FLAG_HB_TIMEOUT) && !(last_tel.flags & PFPA_FLAG_RUNNING) &&
          ocr4a() == vent_counts(), "error %d after %.1f ms, flags 0x%04x, OCR4A %u (vent %u)",
          last_error.code, hb_ms, last_tel.flags, ocr4a(), vent_counts());

    /* 6. over-pressure: the supply jumps (fault injection on the plant); expect a vent */
    hb_on = 1;
    send_start();
    expect_ack(PFPA_MSG_START, PFPA_ACK_OK, -1, "restart_ok");
    settle_ticks(0.5);
    check("restart_clears_latched", running_flag() && !(last_tel.flags & PFPA_FLAG_HB_TIMEOUT),
          "flags 0x%04x", last_tel.flags);
    got_error = 0;
    plant.p = P.p_max + 40e3;
    r = sim_until(0.05, c_error);
    double p_at_trip = last_tel.p;
    settle_ticks(0.003);
    int vent_ok = ocr4a() == vent_counts();
    double p0 = plant.p;
    settle_ticks(0.2);
    check("overpressure_vent", r == 1 && last_error.code == PFPA_ERR_OVERPRESSURE && vent_ok &&
          (last_tel.flags & PFPA_FLAG_OVERPRESSURE) && !(last_tel.flags & PFPA_FLAG_RUNNING) && plant.p < p0,
          "error %d, P at trip %.0f Pa, OCR4A vent %d, flags 0x%04x, chamber %.0f -> %.0f Pa",
          last_error.code, p_at_trip, vent_ok, last_tel.flags, p0, plant.p);
    send_start();
    settle_ticks(0.01);
    check("start_unsafe_or_ok", last_ack.cmd_type == PFPA_MSG_START, "start after vent: result %d", last_ack.result);
    settle_ticks(0.5);

    /* 7. position out of range: the pot reads beyond x_max (fault injection) */
    if (!running_flag()) { send_start(); settle_ticks(0.5); }
    got_error = 0;
    plant.force_x = 1;
    plant.forced_x = P.x_max + 2e-3;
    r = sim_until(0.05, c_error);
    settle_ticks(0.003);
    check("position_range_stop", r == 1 && last_error.code == PFPA_ERR_POS_RANGE && last_error.detail == PFPA_POS_RANGE_ABOVE_X_MAX &&
          (last_tel.flags & PFPA_FLAG_POS_RANGE) && !(last_tel.flags & PFPA_FLAG_RUNNING) &&
          ocr4a() == vent_counts(), "error %d detail %d, flags 0x%04x, OCR4A %u (vent %u)",
          last_error.code, last_error.detail, last_tel.flags, ocr4a(), vent_counts());
    send_start();
    expect_ack(PFPA_MSG_START, PFPA_ACK_UNSAFE, -1, "start_refused_out_of_range");
    plant.force_x = 0;
    settle_ticks(0.01);

    /* 7b. the pot at a rail (code 0: a broken wire; 1023: beyond its travel) trips
     * whatever the calibration, within a tick of the first sample that sees it; START
     * is refused there */
    for (int k = 0; k < 2; k++) {
        send_start();
        expect_ack(PFPA_MSG_START, PFPA_ACK_OK, -1, k ? "start_before_rail_hi" : "start_before_rail_lo");
        settle_ticks(0.2);
        got_error = 0;
        plant.force_x = 1;
        plant.forced_x = k ? P.pos_offset + P.pos_gain * 1100.0 : P.pos_offset - 1e-3;
        uint64_t c_force = avr->cycle;
        r = sim_until(0.05, c_error);
        double lag_ms = (double)(error_cycle - c_force) / 16000.0;
        settle_ticks(0.003);
        /* the conversions run between ticks: the first sample of the rail is used (and
         * trips) by the next tick, so at most 2 ms after the wire breaks, plus the frame */
        check(k ? "rail_hi_trip" : "rail_lo_trip", r == 1 && last_error.code == PFPA_ERR_POS_RANGE &&
              last_error.detail == (k ? PFPA_POS_RANGE_RAIL_HI : PFPA_POS_RANGE_RAIL_LO) && lag_ms <= 2.5 && ocr4a() == vent_counts() && !running_flag(),
              "error %d detail %d %.2f ms after the code changed, flags 0x%04x, OCR4A %u",
              last_error.code, last_error.detail, lag_ms, last_tel.flags, ocr4a());
        if (k) rail_trip_ms[1] = lag_ms; else rail_trip_ms[0] = lag_ms;
        send_start();
        expect_ack(PFPA_MSG_START, PFPA_ACK_UNSAFE, -1, k ? "start_refused_rail_hi" : "start_refused_rail_lo");
        plant.force_x = 0;
        settle_ticks(0.01);
    }

    /* 7c. START from rest, vented at x = 0, with the default calibration: accepted (the
     * default mounting keeps the pot off its rails there) */
    plant_hold_at(0.0);
    settle_ticks(0.003);                /* the firmware samples the resting plant first */
    send_empty(PFPA_MSG_START);
    expect_ack(PFPA_MSG_START, PFPA_ACK_OK, -1, "start_from_rest");
    settle_ticks(0.05);
    send_empty(PFPA_MSG_STOP);
    expect_ack(PFPA_MSG_STOP, PFPA_ACK_OK, -1, "stop_after_start_from_rest");
    settle_ticks(0.01);

    /* a set with another gamma rebuilds the flow table (~0.1 s of loop() time): measure
     * the ACK latency and the telemetry lost meanwhile (stopped, so nothing else runs) */
    double gamma_load_ms = 0.0;
    uint64_t gamma_gaps = 0;
    {
        pfpa_set_params_t q = P;
        q.gamma = 1.3f;
        int mon = cont.monitor;
        uint64_t g0 = cont.tick_gaps;
        cont.monitor = 1;
        uint64_t c1 = avr->cycle;
        send_params(&q);
        got_ack = 0;
        int ra = sim_until(0.5, c_ack);
        gamma_load_ms = (double)(avr->cycle - c1) / 16000.0;
        settle_ticks(0.05);
        gamma_gaps = cont.tick_gaps - g0;
        check("accept_gamma_change", ra == 1 && last_ack.result == PFPA_ACK_OK && gamma_gaps == 0,
              "ACK result %d after %.1f ms, %llu telemetry frames lost meanwhile",
              last_ack.result, gamma_load_ms, (unsigned long long)gamma_gaps);
        cont.monitor = mon;
        cont.tick_gaps = g0;
        send_params(&P);
        got_ack = 0;
        sim_until(0.5, c_ack);
        settle_ticks(0.05);
    }

    /* a model other than the compiled tables: SMC/PIDSMC START refused (the formula path
     * would not fit in the tick), the set itself is valid */
    {
        pfpa_set_params_t q = P;
        q.mass = 0.06f;
        send_params(&q);
        expect_ack(PFPA_MSG_SET_PARAMS, PFPA_ACK_OK, -1, "accept_other_model");
        send_start();
        expect_ack(PFPA_MSG_START, PFPA_ACK_MODEL_NOT_COMPILED, -1, "start_refused_model_not_compiled");
        send_params(&P);
        expect_ack(PFPA_MSG_SET_PARAMS, PFPA_ACK_OK, -1, "accept_params_again");
    }

    /* 8. explicit STOP */
    send_start();
    expect_ack(PFPA_MSG_START, PFPA_ACK_OK, -1, "start_again");
    settle_ticks(0.2);
    send_empty(PFPA_MSG_STOP);
    expect_ack(PFPA_MSG_STOP, PFPA_ACK_OK, -1, "stop_ack");
    settle_ticks(0.003);
    check("stop_valve_safe", !(last_tel.flags & PFPA_FLAG_RUNNING) && ocr4a() == vent_counts() &&
          (last_tel.flags & PFPA_FLAG_SAFE_VALVE), "flags 0x%04x OCR4A %u", last_tel.flags, ocr4a());

    /* 8b. OPEN: the valve command is a square wave generated on the board (no
     * controller); START refused until a program is accepted, a bad program rejected
     * naming its field; telemetry every tick with the programmed command; a trip still
     * vents */
    double open_avg = 0.0, open_max = 0.0;
    uint64_t open_lost = 0, open_frames = 0;
    {
        pfpa_set_params_t q = P;
        q.controller = PFPA_CTRL_OPEN;
        send_params(&q);
        expect_ack(PFPA_MSG_SET_PARAMS, PFPA_ACK_OK, -1, "accept_open_params");
        send_start();
        expect_ack(PFPA_MSG_START, PFPA_ACK_NO_EXCITATION, -1, "open_start_without_program_refused");
        pfpa_set_excitation_t e;
        memset(&e, 0, sizeof e);
        e.exc_kind = PFPA_EXC_SQUARE;
        e.exc_n_levels = 2;
        e.exc_prbs_order = 9;
        e.exc_prbs_seed = 1;
        e.exc_hold_ticks = 0;           /* out of range */
        e.exc_level[0] = 0.3f;
        e.exc_level[1] = -0.3f;
        for (int i = 0; i < PFPA_EXC_MAX_LEVELS; i++) e.exc_dwell[i] = 1;
        host_send(PFPA_MSG_SET_EXCITATION, &e, sizeof e);
        expect_ack(PFPA_MSG_SET_EXCITATION, PFPA_ACK_OUT_OF_RANGE, 4, "reject_bad_excitation");
        e.exc_hold_ticks = 100;         /* 0.2 s period */
        host_send(PFPA_MSG_SET_EXCITATION, &e, sizeof e);
        expect_ack(PFPA_MSG_SET_EXCITATION, PFPA_ACK_OK, PFPA_NO_FIELD, "accept_square_wave");
        opn.on = 1; opn.hold = e.exc_hold_ticks; opn.hi = e.exc_level[0]; opn.lo = e.exc_level[1];
        send_start();
        expect_ack(PFPA_MSG_START, PFPA_ACK_OK, -1, "start_open");
        settle_ticks(0.003);
        uint64_t g0 = cont.seq_gaps + cont.tick_gaps, t0 = cont.telemetry;
        crc0 = rx.crc_errors;
        uint32_t k0 = last_tel.tick;
        isr.bucket = ISR_OPEN;
        r = sim_until(1.5, c_not_running);
        isr.bucket = ISR_IDLE;
        uint32_t open_ticks = last_tel.tick - k0;
        open_lost = cont.seq_gaps + cont.tick_gaps - g0;
        open_frames = cont.telemetry - t0;
        open_avg = stat_avg(&isr.net[ISR_OPEN]);
        open_max = (double)isr.net[ISR_OPEN].max;
        check("open_square_wave", r == 0 && running_flag() && opn.n + 2 >= open_ticks &&
              opn.wrong == 0 && open_lost == 0 && rx.crc_errors == crc0 &&
              open_max <= 0.7 * 16000,
              "%llu running frames over %u ticks, %llu with a command other than the "
              "program's, %llu frames lost; OPEN tick avg %.0f max %.0f cycles",
              (unsigned long long)opn.n, open_ticks, (unsigned long long)opn.wrong,
              (unsigned long long)open_lost, open_avg, open_max);
        opn.on = 0;
        got_error = 0;
        plant.p = P.p_max + 40e3;       /* fault injection: the supply jumps */
        r = sim_until(0.05, c_error);
        settle_ticks(0.003);
        check("open_overpressure_vent", r == 1 && last_error.code == PFPA_ERR_OVERPRESSURE &&
              ocr4a() == vent_counts() && !running_flag() && (last_tel.flags & PFPA_FLAG_OVERPRESSURE),
              "error %d, OCR4A %u (vent %u), flags 0x%04x", last_error.code, ocr4a(),
              vent_counts(), last_tel.flags);
        settle_ticks(0.3);
        send_params(&P);
        expect_ack(PFPA_MSG_SET_PARAMS, PFPA_ACK_OK, -1, "accept_params_after_open");
    }

    /* 9. watchdog: a wrong key is refused; the right one starves the watchdog -> reset */
    uint32_t magic = 0x12345678;
    host_send(PFPA_MSG_WDT_TEST, &magic, 4);
    expect_ack(PFPA_MSG_WDT_TEST, PFPA_ACK_BAD_MAGIC, -1, "wdt_test_bad_magic");
    magic = PFPA_WDT_MAGIC;
    hello_target = n_hello + 1;
    host_send(PFPA_MSG_WDT_TEST, &magic, 4);
    expect_ack(PFPA_MSG_WDT_TEST, PFPA_ACK_OK, -1, "wdt_test_ack");
    uint64_t cw = avr->cycle;
    r = sim_until(1.0, c_hello_n);
    double wdt_ms = (double)(avr->cycle - cw) / 16000.0;
    /* simavr's reset clears the cycle timers: re-arm the plant, UART feed and host */
    avr_cycle_timer_register(avr, PLANT_DT_CYCLES, plant_timer, NULL);
    avr_cycle_timer_register(avr, UART_BYTE_CYCLES, uart_feed_timer, NULL);
    avr_cycle_timer_register(avr, HOST_PERIOD_CYCLES, host_timer, NULL);
    settle_ticks(0.01);
    check("watchdog_reset", r == 1 && (last_hello.reset_cause & 0x08) && (last_tel.flags & PFPA_FLAG_WDT_RESET) &&
          ocr4a() == vent_counts() && !(last_tel.flags & PFPA_FLAG_PARAMS_OK),
          "new HELLO after %.0f ms, reset_cause 0x%02x, flags 0x%04x, OCR4A %u",
          wdt_ms, last_hello.reset_cause, last_tel.flags, ocr4a());

    /* 10. SMC, PID and PIDSMC with the contract's filtered differences (estimator 0)
     * timing (information; short runs) */
    double extra[4][2] = {{0}};
    const int ctrls[3] = {PFPA_CTRL_SMC, PFPA_CTRL_PID, PFPA_CTRL_PIDSMC};
    const char *acc[3] = {"accept_smc", "accept_pid", "accept_pidsmc_differences"};
    const char *sta[3] = {"start_smc", "start_pid", "start_pidsmc_differences"};
    for (int k = 0; k < 3; k++) {
        pfpa_set_params_t q = P;
        q.controller = (uint8_t)ctrls[k];
        if (ctrls[k] == PFPA_CTRL_PID) { q.pid_kp = 493.42f; q.pid_ki = 3100.27f; q.pid_kd = 10.357f; }
        if (k == 2) q.estimator = 0;
        send_params(&q);
        expect_ack(PFPA_MSG_SET_PARAMS, PFPA_ACK_OK, -1, acc[k]);
        send_start();
        expect_ack(PFPA_MSG_START, PFPA_ACK_OK, -1, sta[k]);
        isr.bucket = ISR_SMC + k;
        settle_ticks(1.0);
        isr.bucket = ISR_IDLE;
        send_empty(PFPA_MSG_STOP);
        settle_ticks(0.01);
        extra[k][0] = stat_avg(&isr.net[ISR_SMC + k]);
        extra[k][1] = (double)isr.net[ISR_SMC + k].max;
    }

    /* report */
    long flash = -1, ram = -1;
    if (size_json) {
        FILE *sf = fopen(size_json, "r");
        if (sf) {
            char b[256] = {0};
            size_t nread = fread(b, 1, sizeof b - 1, sf);
            (void)nread;
            fclose(sf);
            char *q = strstr(b, "\"flash_bytes\":");
            if (q) flash = strtol(q + 14, NULL, 10);
            q = strstr(b, "\"ram_bytes\":");
            if (q) ram = strtol(q + 12, NULL, 10);
        }
    }
    /* every run of the session: TELEMETRY's run_tick is 0 at the first running frame and
     * counts with the tick; stopped frames carry the STOPPED marker */
    check("run_tick_counts", rtk.first_bad == 0 && rtk.bad == 0 && rtk.bad_stopped == 0 && rtk.runs >= 4,
          "%llu runs, %llu not starting at k=0, %llu frames off the count, %llu stopped frames "
          "without the STOPPED marker", (unsigned long long)rtk.runs,
          (unsigned long long)rtk.first_bad, (unsigned long long)rtk.bad,
          (unsigned long long)rtk.bad_stopped);
    check("size_known", flash > 0 && ram > 0 && flash < 253952 / 2 && ram < 8192 / 2,
          "flash %ld B, static RAM %ld B", flash, ram);
    FILE *o = fopen(report, "w");
    if (!o) { perror(report); return 2; }
    fprintf(o, "{\n");
    fprintf(o, "  \"controller\": \"PIDSMC\",\n");
    fprintf(o, "  \"isr_avg_cycles\": %.1f,\n  \"isr_max_cycles\": %llu,\n", stat_avg(&isr.net[ISR_PIDSMC]),
            (unsigned long long)isr.net[ISR_PIDSMC].max);
    fprintf(o, "  \"isr_budget_cycles\": 16000,\n");
    fprintf(o, "  \"isr_gross_avg_cycles\": %.1f,\n  \"isr_gross_max_cycles\": %llu,\n",
            stat_avg(&isr.gross[ISR_PIDSMC]), (unsigned long long)isr.gross[ISR_PIDSMC].max);
    fprintf(o, "  \"isr_pin_avg_cycles\": %.1f,\n  \"isr_pin_max_cycles\": %llu,\n",
            stat_avg(&isr.pin[ISR_PIDSMC]), (unsigned long long)isr.pin[ISR_PIDSMC].max);
    fprintf(o, "  \"isr_idle_avg_cycles\": %.1f,\n", stat_avg(&isr.net[ISR_IDLE]));
    fprintf(o, "  \"control_law_pin_avg_cycles\": %.1f,\n  \"control_law_pin_max_cycles\": %llu,\n",
            stat_avg(&pa1[ISR_PIDSMC]), (unsigned long long)pa1[ISR_PIDSMC].max);
    fprintf(o, "  \"smc_isr_avg_cycles\": %.1f,\n  \"smc_isr_max_cycles\": %.0f,\n", extra[0][0], extra[0][1]);
    fprintf(o, "  \"pid_isr_avg_cycles\": %.1f,\n  \"pid_isr_max_cycles\": %.0f,\n", extra[1][0], extra[1][1]);
    fprintf(o, "  \"estimator\": %u,\n", (unsigned)P.estimator);
    fprintf(o, "  \"pidsmc_differences_isr_avg_cycles\": %.1f,\n  \"pidsmc_differences_isr_max_cycles\": %.0f,\n",
            extra[2][0], extra[2][1]);
    fprintf(o, "  \"open_isr_avg_cycles\": %.1f,\n  \"open_isr_max_cycles\": %.0f,\n", open_avg, open_max);
    fprintf(o, "  \"open_telemetry_frames\": %llu,\n  \"open_lost_frames\": %llu,\n",
            (unsigned long long)open_frames, (unsigned long long)open_lost);
    fprintf(o, "  \"ticks\": %llu,\n", (unsigned long long)isr.net[ISR_PIDSMC].n);
    fprintf(o, "  \"telemetry_frames\": %llu,\n", (unsigned long long)tel_main);
    fprintf(o, "  \"lost_frames\": %llu,\n", (unsigned long long)seq_gaps_main);
    fprintf(o, "  \"lost_frames_all_phases\": %llu,\n", (unsigned long long)(cont.seq_gaps + cont.tick_gaps));
    fprintf(o, "  \"crc_errors\": %u,\n", rx.crc_errors);
    fprintf(o, "  \"run_seconds\": %.3f,\n", ticks_run / 1000.0);
    fprintf(o, "  \"tracking_rms_m\": %.6g,\n  \"tracking_max_m\": %.6g,\n",
            trk.n ? sqrt(trk.se2 / trk.n) : -1.0, trk.emax);
    fprintf(o, "  \"saturated_fraction\": %.4f,\n", trk.n ? (double)trk.sat / trk.n : -1.0);
    fprintf(o, "  \"overrun_ticks\": %llu,\n", (unsigned long long)trk.overruns);
    fprintf(o, "  \"fw_reported_isr_avg_cycles\": %.1f,\n  \"fw_reported_isr_max_cycles\": %u,\n",
            trk.fw_cycles_n ? (double)trk.fw_cycles_sum / trk.fw_cycles_n : -1.0, trk.fw_cycles_max);
    fprintf(o, "  \"param_load_ms\": %.2f,\n", load_ms);
    fprintf(o, "  \"param_load_gamma_change_ms\": %.1f,\n", gamma_load_ms);
    fprintf(o, "  \"telemetry_lost_during_gamma_change\": %llu,\n", (unsigned long long)gamma_gaps);
    fprintf(o, "  \"heartbeat_trip_ms\": %.2f,\n", hb_ms);
    fprintf(o, "  \"rail_trip_ms\": [%.2f, %.2f],\n", rail_trip_ms[0], rail_trip_ms[1]);
    fprintf(o, "  \"watchdog_reset_ms\": %.1f,\n", wdt_ms);
    fprintf(o, "  \"flash_bytes\": %ld,\n  \"ram_bytes\": %ld,\n", flash, ram);
    fprintf(o, "  \"elf_text_data_bytes\": %u,\n", fw.flashsize + fw.datasize);
    fprintf(o, "  \"simulated_seconds\": %.3f,\n", sim_s());
    write_checks(o);
    fclose(o);
    fprintf(stderr, "%d checks, %d failed; report in %s\n", n_checks, n_failed, report);
    if (prof_file) {
        FILE *pf = fopen(prof_file, "w");
        if (pf) {
            for (uint32_t w = 0; w < 128 * 1024; w++)
                if (prof_hist[w]) fprintf(pf, "%x %u\n", w * 2, prof_hist[w] * PROF_PERIOD);
            fclose(pf);
        }
    }
    return n_failed ? 1 : 0;
}
