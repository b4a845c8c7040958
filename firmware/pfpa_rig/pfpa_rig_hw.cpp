/* pfpa_rig_hw.cpp -- the ATmega2560 side: timers, ADC, PWM, UART ring buffers, the
 * 1 kHz control interrupt, the command dispatcher and the safety logic.
 *
 * Pins (Arduino MEGA 2560):
 *   A0  position (string potentiometer wiper, 0..5 V)
 *   A1  pressure (MPX5700GP Vout, ratiometric to the 5 V supply)
 *   D6  valve command PWM (OC4A, Timer4 fast PWM, 10 kHz, 1600 steps) -> RC filter -> amp
 *   D22 (PA0) high while the control interrupt runs (scope / simavr timing pin)
 *   D0/D1 USART0 (the USB serial), 1,000,000 Bd 8N1
 * Timers: Timer1 CTC at 1 kHz (control tick; its counter also times the tick),
 *   Timer4 valve PWM. Timer0's millis() interrupt is switched off (not used, and it would
 *   add jitter inside the tick).
 *
 * Concurrency: the control interrupt re-enables interrupts after masking itself, so the
 * UART and ADC interrupts nest inside it (at 1 Mbaud a byte arrives every 160 cycles; a
 * tick that blocked them would lose received bytes and stall telemetry). The control
 * interrupt is the only producer of the TX ring: loop() hands its replies over through
 * a small mailbox that the next tick copies out (so sequence numbers stay in order).
 * loop() is the only reader of the RX ring and the only writer of the inactive
 * parameter set; it swaps the active set with a single byte write.
 */
#ifdef __AVR__
#include <avr/io.h>
#include <avr/interrupt.h>
#include <avr/wdt.h>
#include <string.h>
#include "pfpa_control.h"
#include "pfpa_excitation.h"
#include "pfpa_protocol.h"
#include "pfpa_rig_hw.h"

#define TICK_OCR 1999u              /* 16 MHz / 8 / 2000 = 1 kHz */
#define TICK_EXIT_COUNTS 12u        /* Timer1 counts (8 cycles) the interrupt's exit takes at
                                     * most after its overrun check (disassembly: 32 POPs,
                                     * 2 OUTs, the stores before them and RETI: ~85 cycles) */
#define SAFE_U (-1.0f)              /* safe state: full vent */
#define RX_PER_PASS 64u            /* bytes decoded per loop() pass at most */
/* The TX ring holds at most PFPA_TX_WINDOW bytes (protocol_gen.h): loop() never runs
 * during the tick, so what the ring holds when a tick starts is the most the UDRE
 * interrupt can send, nested, inside it (37 cycles a byte). Frames are staged whole and
 * copied into the ring as it drains, so a frame longer than the window still goes out. */
#define LATCHED (PFPA_FLAG_HB_TIMEOUT | PFPA_FLAG_OVERPRESSURE | PFPA_FLAG_POS_RANGE | PFPA_FLAG_OVERRUN)

/* ---- reset cause, kept before anything clears it --------------------------------------- */
uint8_t pfpa_mcusr __attribute__((section(".noinit")));
extern "C" void pfpa_save_mcusr(void) __attribute__((naked, used, section(".init3")));
extern "C" void pfpa_save_mcusr(void) {
    pfpa_mcusr = MCUSR;
    MCUSR = 0;
    wdt_disable();
}

/* ---- UART0 ring buffers ---------------------------------------------------------------- */
/* Each ring is 256 bytes on a 256-byte boundary, so a slot's address is (page, index):
 * the interrupts step an index with the pointer's post-increment and compare it with
 * CPSE, neither of which touches SREG. Placed in .data, whose start (0x200) is such a
 * boundary, and first there, so that the alignment costs no padding (the RAM check in
 * tests/test_firmware_simavr.py would see any). */
static struct {
    uint8_t rx[256];
    uint8_t tx[256];
} rings __attribute__((section(".data"), aligned(256), used));
#define rx_buf rings.rx
#define tx_buf rings.tx
/* The three indices an interrupt reads or writes on every byte live in the general
 * purpose I/O registers (IN/OUT: one cycle, LDS/STS: two); nothing else uses them. */
#define rx_head GPIOR0                      /* RX interrupt: read and written */
#define rx_tail GPIOR1                      /* RX interrupt: read */
#define tx_tail GPIOR2                      /* UDRE interrupt: read and written */
static volatile uint8_t tx_head;
static volatile uint8_t rx_overflow;       /* bytes dropped since the last telemetry */
static volatile uint16_t rx_dropped16;      /* ... since loop() last looked */
static uint32_t rx_overflow_bytes;          /* ... since boot (LINK_STATUS) */

/* At 1 Mbaud each direction interrupts every 160 cycles, and both nest inside the control
 * tick: their cost stretches the tick (at line rate in, telemetry out, about a third of
 * the CPU). Written by hand: three registers saved, and on the byte path no instruction
 * that changes SREG, so SREG is not saved either: 36 cycles a byte received, 37 sent, interrupt entry
 * and RETI included (the compiler's version: ~73, a first hand-written one: 54). C equivalent
 * of each is in the comment above it. */

/* b = UDR0; rx_buf[rx_head] = b (the free slot: the reader never reads index rx_head);
 * n = rx_head + 1; if (n != rx_tail) rx_head = n;
 * else { rx_dropped16++; rx_overflow = 1; }   (the loop folds rx_dropped16 into
 * rx_overflow_bytes every pass: 16 bits cover 0.65 s of line, the loop's longest pause
 * is the 0.18 s of a flow-table rebuild) */
ISR(USART0_RX_vect, ISR_NAKED) {
    asm volatile(
        "push r24"                  "\n\t"
        "push r30"                  "\n\t"
        "push r31"                  "\n\t"
        "in r30, %[head]"           "\n\t"
        "ldi r31, hi8(%[buf])"      "\n\t"
        "lds r24, %[udr]"           "\n\t"
        "st Z+, r24"                "\n\t"      /* r30 = rx_head + 1 (mod 256) */
        "in r24, %[tail]"           "\n\t"
        "cpse r30, r24"             "\n\t"
        "rjmp 1f"                   "\n\t"
        /* full: the byte is dropped and counted (this path changes SREG: saved) */
        "in r24, __SREG__"          "\n\t"
        "lds r30, %[cnt]"           "\n\t"
        "lds r31, %[cnt]+1"         "\n\t"
        "adiw r30, 1"               "\n\t"
        "sts %[cnt]+1, r31"         "\n\t"
        "sts %[cnt], r30"           "\n\t"
        "out __SREG__, r24"         "\n\t"
        "ldi r24, 1"                "\n\t"
        "sts %[ovf], r24"           "\n\t"
        "rjmp 2f"                   "\n\t"
        "1: out %[head], r30"       "\n\t"
        "2: pop r31"                "\n\t"
        "pop r30"                   "\n\t"
        "pop r24"                   "\n\t"
        "reti"
        :: [udr] "n" (_SFR_MEM_ADDR(UDR0)), [head] "I" (_SFR_IO_ADDR(rx_head)),
           [tail] "I" (_SFR_IO_ADDR(rx_tail)), [buf] "i" (rx_buf), [ovf] "i" (&rx_overflow), [cnt] "i" (&rx_dropped16));
}

/* t = tx_tail; if (t != tx_head) { UDR0 = tx_buf[t]; tx_tail = t + 1; }
 * else UCSR0B &= ~_BV(UDRIE0); */
ISR(USART0_UDRE_vect, ISR_NAKED) {
    asm volatile(
        "push r24"                  "\n\t"
        "push r30"                  "\n\t"
        "push r31"                  "\n\t"
        "in r30, %[tail]"           "\n\t"
        "lds r24, %[head]"          "\n\t"
        "cpse r30, r24"             "\n\t"
        "rjmp 1f"                   "\n\t"
        /* empty: stop the interrupt (this path changes SREG: saved) */
        "in r31, __SREG__"          "\n\t"
        "lds r24, %[ucsrb]"         "\n\t"
        "andi r24, %[mask]"         "\n\t"
        "sts %[ucsrb], r24"         "\n\t"
        "out __SREG__, r31"         "\n\t"
        "rjmp 2f"                   "\n\t"
        "1: ldi r31, hi8(%[buf])"   "\n\t"
        "ld r24, Z+"                "\n\t"      /* r30 = tx_tail + 1 (mod 256) */
        "sts %[udr], r24"           "\n\t"
        "out %[tail], r30"          "\n\t"
        "2: pop r31"                "\n\t"
        "pop r30"                   "\n\t"
        "pop r24"                   "\n\t"
        "reti"
        :: [udr] "n" (_SFR_MEM_ADDR(UDR0)), [ucsrb] "n" (_SFR_MEM_ADDR(UCSR0B)),
           [mask] "n" (0xFF & ~_BV(UDRIE0)), [head] "i" (&tx_head),
           [tail] "I" (_SFR_IO_ADDR(tx_tail)), [buf] "i" (tx_buf));
}

/* ---- ADC: two conversions per tick, interrupt driven ------------------------------------ */
static volatile uint16_t adc_res[2];
static volatile uint8_t adc_ch;

ISR(ADC_vect) {
    uint16_t v = ADC;
    if (adc_ch == 0) {
        adc_res[0] = v;
        adc_ch = 1;
        ADMUX = _BV(REFS0) | 1;
        ADCSRA |= _BV(ADSC);
    } else {
        adc_res[1] = v;
    }
}

/* ---- shared state ---------------------------------------------------------------------- */
static pfpa_cfg_t cfgs[2];
static volatile uint8_t cfg_active;
#define st pfpa_fw_state      /* the controller state (pfpa_control.cpp) */
static volatile uint8_t running, params_ok;
/* the OPEN mode's program: written by loop() only while stopped (SET_EXCITATION is BUSY
 * while running), read by the tick only while running */
static pfpa_exc_t exc;
static uint8_t exc_ok;
static volatile uint8_t cmd_start, cmd_stop, hb_seen, rx_error_seen, wdt_hang;
static volatile uint16_t flags;
static volatile uint32_t tick;
static uint16_t hb_ms, last_isr_cycles, tx_seq;
static uint8_t tx_dropped;                  /* a frame dropped since the last telemetry */
static volatile uint32_t tx_dropped_frames; /* ... since boot (the tick and loop() count) */
static volatile uint8_t rx_unknown_seen;    /* an unknown type or length since the last telemetry */
/* loop()'s link counters since boot (LINK_STATUS; the decoder keeps its own three) */
static uint32_t rx_bytes, rx_frame_bytes, rx_frames, unknown_type_frames, bad_length_frames;
static uint32_t rx_flushed_bytes;           /* the RX backlog thrown away after an overflow */
static uint32_t loop_max_ms;                /* the longest time between two loop() passes */
static volatile uint16_t last_cx, last_cp;  /* the last tick's ADC codes (START's check) */
static float last_xd, last_u = SAFE_U;

/* Control interrupt -> loop() queue of outgoing messages (telemetry, errors). loop() is
 * the only producer of the TX ring: it frames these (sequence number, CRC) in order with
 * its own replies. 16 entries = 16 ms of telemetry if loop() is held up. */
typedef struct { uint8_t type, len; uint8_t payload[sizeof(pfpa_telemetry_t)]; } out_msg_t;
#define OUTQ 16
static out_msg_t outq[OUTQ];
static volatile uint8_t oq_head, oq_tail;

static void out_push(uint8_t type, const void *payload, uint8_t len) {
    uint8_t h = oq_head, n = (uint8_t)((h + 1) & (OUTQ - 1));
    if (n == oq_tail) { tx_dropped = 1; tx_dropped_frames++; return; }
    outq[h].type = type;
    outq[h].len = len;
    memcpy(outq[h].payload, payload, len);
    oq_head = n;
}

/* The frame being sent (loop() only): framed whole here (sequence number, CRC), then
 * copied into the TX ring as far as the window allows, on this pass and the next ones. */
static uint8_t stage[PFPA_HEADER_LEN + PFPA_LINK_STATUS_LEN + PFPA_CRC_LEN];
static uint8_t stage_len, stage_pos;        /* stage_pos == stage_len: nothing staged */
typedef char stage_fits_telemetry[(PFPA_TELEMETRY_LEN <= PFPA_LINK_STATUS_LEN) ? 1 : -1];

/* pfpa_frame_encode's frame, its payload copied and CRC'd in one pass */
static void stage_frame(uint8_t type, const void *payload, uint8_t len) {
    uint16_t seq = tx_seq++;
    uint8_t hdr[4] = {type, len, (uint8_t)seq, (uint8_t)(seq >> 8)};
    uint16_t crc = 0xFFFFu;
    uint8_t *o = stage;
    *o++ = PFPA_SYNC0;
    *o++ = PFPA_SYNC1;
    for (uint8_t i = 0; i < 4; i++) { crc = pfpa_crc16_update(crc, hdr[i]); *o++ = hdr[i]; }
    const uint8_t *p = (const uint8_t *)payload;
    for (uint8_t i = len; i; i--) { uint8_t b = *p++; crc = pfpa_crc16_update(crc, b); *o++ = b; }
    *o++ = (uint8_t)crc;
    *o = (uint8_t)(crc >> 8);
    stage_len = (uint8_t)(len + PFPA_HEADER_LEN + PFPA_CRC_LEN);
    stage_pos = 0;
}

/* Copy the staged frame into the TX ring up to the window; 1 once it is all in. */
static inline uint8_t tx_feed(void) {
    uint8_t pos = stage_pos, len = stage_len;
    if (pos == len) return 1;
    uint8_t h = tx_head, fill = (uint8_t)(h - tx_tail);
    if (fill >= PFPA_TX_WINDOW) return 0;
    uint8_t k = (uint8_t)(PFPA_TX_WINDOW - fill);
    if (k > (uint8_t)(len - pos)) k = (uint8_t)(len - pos);
    const uint8_t *src = stage + pos;
    pos = (uint8_t)(pos + k);
    /* the ring is 256 B on a 256-byte boundary: a slot's address is (page, index) */
    for (; k; k--) *(uint8_t *)(((uint16_t)(uintptr_t)tx_buf & 0xFF00u) | h++) = *src++;
    stage_pos = pos;
    cli();
    tx_head = h;
    UCSR0B |= _BV(UDRIE0);
    sei();
    return pos == len;
}

/* loop()'s replies. HELLO and LINK_STATUS are coalesced: a request while one is pending
 * is answered by the same reply (LINK_STATUS reads its counters when it is framed). ACKs
 * (and ERROR UNKNOWN_TYPE) answer one frame each and wait in a small queue; loop()
 * decodes no further frame while it is full, so a flood of such requests backs up into
 * the RX ring (whose overflow is counted). Replies are framed within a budget of
 * PFPA_REPLY_BYTES_PER_TICK bytes a tick (up to PFPA_REPLY_BURST_BYTES saved up), so
 * that no rate of requests takes the line from the telemetry. */
typedef struct { uint8_t type, len; uint8_t payload[PFPA_ERROR_LEN]; } reply_t;
typedef char reply_fits_ack[(PFPA_ACK_LEN <= PFPA_ERROR_LEN) ? 1 : -1];
#define REPLYQ 4
static reply_t replyq[REPLYQ];
static uint8_t rq_head, rq_tail;
static uint8_t hello_pending, link_status_pending;
static uint16_t reply_credit = PFPA_REPLY_BURST_BYTES;
static uint32_t credit_tick;
static uint8_t reply_room(void) { return (uint8_t)((rq_head + 1) % REPLYQ) != rq_tail; }

static void post(uint8_t type, const void *payload, uint8_t len) {
    reply_t *r = &replyq[rq_head];      /* room: loop() checks reply_room() first */
    r->type = type;
    r->len = len;
    memcpy(r->payload, payload, len);
    rq_head = (uint8_t)((rq_head + 1) % REPLYQ);
}

/* out of line: pump_tx runs every 16 bytes decoded, and these two (a 56-byte record on
 * the stack, the HELLO constants) would weigh on every call */
static void stage_hello(void) __attribute__((noinline));
static void stage_link_status(void) __attribute__((noinline));

/* The budget, refilled by the ticks since the last look (loop() only). */
static void refill_credit(void) {
    cli();
    uint32_t t = tick;
    sei();
    uint32_t dt = t - credit_tick;
    credit_tick = t;
    if (dt > PFPA_REPLY_BURST_BYTES) dt = PFPA_REPLY_BURST_BYTES;
    uint16_t c = (uint16_t)(reply_credit + (uint16_t)dt * PFPA_REPLY_BYTES_PER_TICK);
    reply_credit = c > PFPA_REPLY_BURST_BYTES ? PFPA_REPLY_BURST_BYTES : c;
}

/* Stage the next reply if the budget has its length; 1 if one was staged. */
static uint8_t spend(uint8_t payload_len) {
    uint8_t n = (uint8_t)(payload_len + PFPA_HEADER_LEN + PFPA_CRC_LEN);
    if (reply_credit < n) return 0;
    reply_credit = (uint16_t)(reply_credit - n);
    return 1;
}
static uint8_t stage_reply(void) __attribute__((noinline));
static uint8_t stage_reply(void) {
    if (rq_tail != rq_head) {           /* ACKs first, in order */
        if (!spend(replyq[rq_tail].len)) return 0;
        stage_frame(replyq[rq_tail].type, replyq[rq_tail].payload, replyq[rq_tail].len);
        rq_tail = (uint8_t)((rq_tail + 1) % REPLYQ);
        return 1;
    }
    if (hello_pending && spend(PFPA_HELLO_LEN)) { hello_pending = 0; stage_hello(); return 1; }
    if (link_status_pending && spend(PFPA_LINK_STATUS_LEN)) {
        link_status_pending = 0;
        stage_link_status();
        return 1;
    }
    return 0;
}

/* Feed the TX ring: the staged frame's rest, then the replies within their budget (an
 * ACK does not wait behind a telemetry backlog), then the tick's telemetry and errors in
 * their order; at most what was queued on entry (the tick queues one frame a
 * millisecond, and framing one can take the loop's whole share of a millisecond: an
 * open-ended loop here would not end). The window ends it earlier while the line is busy. */
static void pump_tx(uint8_t replies_only) {
    for (uint8_t head = oq_head;;) {
        if (!tx_feed()) return;
        if (rq_tail != rq_head || hello_pending || link_status_pending) {
            refill_credit();
            if (stage_reply()) continue;
        }
        if (replies_only || oq_tail == head) return;
        uint8_t q = oq_tail;
        stage_frame(outq[q].type, outq[q].payload, outq[q].len);
        oq_tail = (uint8_t)((q + 1) & (OUTQ - 1));
    }
}

static void send_error(uint8_t code, uint8_t detail) {
    pfpa_error_t e;
    e.code = code;
    e.detail = detail;
    e.tick = tick;
    out_push(PFPA_MSG_ERROR, &e, sizeof e);
}

static void trip(uint8_t code, uint16_t flag, uint8_t detail) {
    running = 0;
    flags |= flag;
    send_error(code, detail);
}

/* ---- the 1 kHz tick ------------------------------------------------------------------- */
static void tick_body(void) {
    const pfpa_cfg_t *c = &cfgs[cfg_active];
    /* 1. sample: the conversions started one tick ago; start the next pair now */
    uint16_t cx = adc_res[0], cp = adc_res[1];
    adc_ch = 0;
    ADMUX = _BV(REFS0);
    ADCSRA |= _BV(ADSC);

    if (cmd_stop) { cmd_stop = 0; running = 0; }
    if (cmd_start) {                    /* only set while stopped (START is BUSY running) */
        cmd_start = 0;                  /* (loop() reset the state: see START) */
        flags &= (uint16_t)~LATCHED;
        hb_ms = 0;
        running = 1;
    }
    if (hb_seen) { hb_seen = 0; hb_ms = 0; }
    else if (hb_ms != 0xFFFFu) hb_ms++;

    float u = SAFE_U;
    uint8_t ran = 0, open_loop = c->tk.controller == PFPA_CTRL_OPEN;
    uint16_t f = flags & (uint16_t)~(PFPA_FLAG_U_SATURATED | PFPA_FLAG_G_GUARD);
    if (running) {
        uint8_t lim = pfpa_limit_trip(c, cx, cp);   /* P > p_max, x < x_min, x > x_max */
        if (lim == PFPA_TRIP_OVERPRESSURE) trip(PFPA_ERR_OVERPRESSURE, PFPA_FLAG_OVERPRESSURE, 0);
        else if (lim == PFPA_TRIP_X_BELOW) trip(PFPA_ERR_POS_RANGE, PFPA_FLAG_POS_RANGE, PFPA_POS_RANGE_BELOW_X_MIN);
        else if (lim == PFPA_TRIP_X_ABOVE) trip(PFPA_ERR_POS_RANGE, PFPA_FLAG_POS_RANGE, PFPA_POS_RANGE_ABOVE_X_MAX);
        else if (lim == PFPA_TRIP_X_RAIL_LO) trip(PFPA_ERR_POS_RANGE, PFPA_FLAG_POS_RANGE, PFPA_POS_RANGE_RAIL_LO);
        else if (lim == PFPA_TRIP_X_RAIL_HI) trip(PFPA_ERR_POS_RANGE, PFPA_FLAG_POS_RANGE, PFPA_POS_RANGE_RAIL_HI);
        else if (hb_ms >= c->hb_ticks) trip(PFPA_ERR_HB_TIMEOUT, PFPA_FLAG_HB_TIMEOUT, 0);
        else if (open_loop) {
            /* OPEN: the program's command for run tick k (no controller) */
            u = pfpa_exc_tick(&exc);
            st.k = exc.k;
            ran = 1;
            last_xd = c->tk.xoff;
        } else {
            PORTA |= _BV(PA1);
            u = pfpa_fw_tick_codes(c, cx, cp);
            PORTA &= (uint8_t)~_BV(PA1);
            ran = 1;
            last_xd = st.xd;
            if (st.saturated) f |= PFPA_FLAG_U_SATURATED;
            if (st.g_guard) f |= PFPA_FLAG_G_GUARD;
        }
        f |= flags & LATCHED;   /* a trip just now */
    }
    /* 7. valve (safe state unless the controller ran); the counts go into the telemetry */
    uint16_t valve_counts = pfpa_valve_counts(c, u);
    OCR4A = valve_counts;
    last_u = u;
    /* the sampled values: those the tick used, or converted the same way (saves two calls
     * and table reads per tick when the controller ran) */
    float x, p;
    if (ran && !open_loop) { x = st.x_prev; p = st.p; }
    else { x = pfpa_position_from_adc(c, cx); p = pfpa_pressure_from_adc(c, cp); }
    last_cx = cx;
    last_cp = cp;

    if (running) f |= PFPA_FLAG_RUNNING; else f &= (uint16_t)~PFPA_FLAG_RUNNING;
    if (!running) f |= PFPA_FLAG_SAFE_VALVE;     /* stopped: u is SAFE_U (no float compare) */ else f &= (uint16_t)~PFPA_FLAG_SAFE_VALVE;
    if (params_ok) f |= PFPA_FLAG_PARAMS_OK;
    if (tx_dropped) { f |= PFPA_FLAG_TX_DROPPED; tx_dropped = 0; } else f &= (uint16_t)~PFPA_FLAG_TX_DROPPED;
    f &= (uint16_t)~(PFPA_FLAG_RX_ERROR | PFPA_FLAG_RX_OVERFLOW | PFPA_FLAG_RX_UNKNOWN);
    if (rx_error_seen) { f |= PFPA_FLAG_RX_ERROR; rx_error_seen = 0; }
    if (rx_overflow) { f |= PFPA_FLAG_RX_OVERFLOW; rx_overflow = 0; }
    if (rx_unknown_seen) { f |= PFPA_FLAG_RX_UNKNOWN; rx_unknown_seen = 0; }
    flags = f;

    /* the tick's record, written in place into the queue (loop() frames it) */
    {
        uint8_t h = oq_head, n = (uint8_t)((h + 1) & (OUTQ - 1));
        if (n == oq_tail) { tx_dropped = 1; tx_dropped_frames++; }
        else {
            out_msg_t *m = &outq[h];
            pfpa_telemetry_t *t = (pfpa_telemetry_t *)m->payload;
            m->type = PFPA_MSG_TELEMETRY;
            m->len = sizeof *t;
            t->tick = tick;
            t->run_tick = ran ? st.k - 1u : PFPA_RUN_TICK_STOPPED;   /* the k this tick ran */
            t->x = x;
            t->p = p;
            t->xd = running ? last_xd : c->tk.xoff;
            t->u = u;
            t->valve_counts = valve_counts;
            t->flags = f;
            t->isr_cycles = last_isr_cycles;
            oq_head = n;
        }
    }
    tick++;
}

ISR(TIMER1_COMPA_vect) {
    PORTA |= _BV(PA0);
    TIMSK1 &= (uint8_t)~_BV(OCIE1A);   /* no re-entry, then let UART/ADC interrupts nest */
    sei();
    tick_body();
    cli();
    uint16_t counts = TCNT1;
    /* the next compare already happened, or comes before this interrupt's exit (its
     * register restores and RETI, ~80 cycles after this read) is done: an overrun,
     * reported once per latch (the flag stays in every telemetry frame until START) */
    if ((TIFR1 & _BV(OCF1A)) || counts > TICK_OCR - TICK_EXIT_COUNTS) {
        if (!(flags & PFPA_FLAG_OVERRUN)) send_error(PFPA_ERR_OVERRUN, 0);
        flags |= PFPA_FLAG_OVERRUN;
        counts = 0xFFFFu / 8u;
    }
    last_isr_cycles = (uint16_t)(counts * 8u);
    TIMSK1 |= _BV(OCIE1A);
    PORTA &= (uint8_t)~_BV(PA0);
}

/* ---- commands (loop context) ------------------------------------------------------------ */
static pfpa_decoder_t dec;

static void ack(uint8_t type, uint16_t seq, uint8_t result, uint8_t field) {
    pfpa_ack_t a;
    a.cmd_type = type;
    a.cmd_seq = seq;
    a.result = result;
    a.field = field;
    post(PFPA_MSG_ACK, &a, sizeof a);
}

static void send_hello(void) {
    pfpa_hello_t h;
    h.protocol_version = PFPA_PROTOCOL_VERSION;
    h.fw_major = PFPA_FW_MAJOR;
    h.fw_minor = PFPA_FW_MINOR;
    h.fw_patch = PFPA_FW_PATCH;
    h.reset_cause = pfpa_mcusr;
    h.max_payload = PFPA_MAX_PAYLOAD;
    h.set_params_len = PFPA_SET_PARAMS_LEN;
    h.f_cpu = F_CPU;
    h.tick_hz = PFPA_TICK_HZ;
    h.baud = PFPA_BAUD;
    stage_frame(PFPA_MSG_HELLO, &h, sizeof h);
}
static void stage_hello(void) { send_hello(); }

static void stage_link_status(void) {
    pfpa_link_status_t s;
    cli();
    s.tick = tick;
    s.rx_overflow_bytes = rx_overflow_bytes + rx_dropped16;
    s.tx_dropped_frames = tx_dropped_frames;
    sei();
    s.loop_max_ms = loop_max_ms;
    loop_max_ms = 0;
    s.rx_bytes = rx_bytes;
    s.rx_flushed_bytes = rx_flushed_bytes;
    s.rx_frame_bytes = rx_frame_bytes;
    s.rx_discarded_bytes = dec.discarded;
    s.rx_pending_bytes = (uint32_t)dec.n - (dec.ready ? dec.frame_len : 0u);  /* not the frame in hand */
    s.crc_errors = dec.crc_errors;
    s.length_errors = dec.length_errors;
    s.rx_frames = rx_frames;
    s.unknown_type_frames = unknown_type_frames;
    s.bad_length_frames = bad_length_frames;
    stage_frame(PFPA_MSG_LINK_STATUS, &s, sizeof s);
}

static void handle_frame(void) {
    uint8_t type = pfpa_frame_type(&dec), len = pfpa_frame_len(&dec);
    uint16_t seq = pfpa_frame_seq(&dec);
    const uint8_t *pl = pfpa_frame_payload(&dec);
    /* a heartbeat: a host->fw type of the protocol with its length (the firmware's own
     * frames echoed back, unknown types or wrong lengths keep no run alive) */
    rx_frames++;
    rx_frame_bytes += (uint32_t)len + PFPA_HEADER_LEN + PFPA_CRC_LEN;
    if (pfpa_is_host_frame(type, len)) hb_seen = 1;
    else {
        rx_unknown_seen = 1;
        if (pfpa_host_frame_len(type) != PFPA_NO_LEN) bad_length_frames++;
        else unknown_type_frames++;
    }
    switch (type) {
    case PFPA_MSG_HELLO_REQ:
        if (len != PFPA_HELLO_REQ_LEN) ack(type, seq, PFPA_ACK_BAD_LENGTH, PFPA_NO_FIELD);
        else hello_pending = 1;
        break;
    case PFPA_MSG_SET_PARAMS: {
        uint8_t field = PFPA_NO_FIELD, res;
        if (running || cmd_start) res = PFPA_ACK_BUSY;
        else {
            uint8_t next = (uint8_t)(cfg_active ^ 1);
            /* start from the active flow table: rebuilt only if gamma changes */
            cfgs[next].psi_gamma = cfgs[cfg_active].psi_gamma;
            memcpy(cfgs[next].psi_w, cfgs[cfg_active].psi_w, sizeof cfgs[next].psi_w);
            res = pfpa_cfg_load(&cfgs[next], pl, len, PFPA_PWM_TOP, &field);
            if (res == PFPA_ACK_OK) { cfg_active = next; params_ok = 1; }
        }
        ack(type, seq, res, field);
        break;
    }
    case PFPA_MSG_SET_EXCITATION: {
        uint8_t field = PFPA_NO_FIELD, res;
        if (running || cmd_start) res = PFPA_ACK_BUSY;
        else {
            res = pfpa_exc_load(&exc, pl, len, &field);
            if (res == PFPA_ACK_OK) exc_ok = 1;
        }
        ack(type, seq, res, field);
        break;
    }
    case PFPA_MSG_START: {
        uint8_t res = PFPA_ACK_OK;
        if (len != PFPA_START_LEN) res = PFPA_ACK_BAD_LENGTH;
        else if (running || cmd_start) res = PFPA_ACK_BUSY;   /* the run goes on */
        else if (!params_ok) res = PFPA_ACK_NO_PARAMS;
        else {
            const pfpa_cfg_t *c = &cfgs[cfg_active];
            cli();
            uint16_t cx = last_cx, cp = last_cp;
            sei();
            uint8_t open_loop = c->tk.controller == PFPA_CTRL_OPEN;
            if (pfpa_limit_trip(c, cx, cp) != PFPA_TRIP_NONE) res = PFPA_ACK_UNSAFE;
            else if (open_loop && !exc_ok) res = PFPA_ACK_NO_EXCITATION;
            else if (!open_loop && c->tk.controller != PFPA_CTRL_PID && !c->tk.fast)
                res = PFPA_ACK_MODEL_NOT_COMPILED;
            else {
                /* the tick's constants to their fixed address (pfpa_fw_tick) and the
                 * controller state reset: stopped here, so the tick reads neither. Not in
                 * the tick: the reset's two float divisions and memset (~1,500 cycles)
                 * would stretch the first running tick. */
                memcpy(&pfpa_fw_tick, &c->tk, sizeof pfpa_fw_tick);
                pfpa_ctl_start(&st, c);
                if (open_loop) pfpa_exc_start(&exc);
                cmd_start = 1;
            }
        }
        ack(type, seq, res, PFPA_NO_FIELD);
        break;
    }
    case PFPA_MSG_STOP:
        if (len != PFPA_STOP_LEN) { ack(type, seq, PFPA_ACK_BAD_LENGTH, PFPA_NO_FIELD); break; }
        cmd_stop = 1;
        ack(type, seq, PFPA_ACK_OK, PFPA_NO_FIELD);
        break;
    case PFPA_MSG_HEARTBEAT:
        if (len != PFPA_HEARTBEAT_LEN) ack(type, seq, PFPA_ACK_BAD_LENGTH, PFPA_NO_FIELD);
        break;
    case PFPA_MSG_LINK_STATUS_REQ:
        if (len != PFPA_LINK_STATUS_REQ_LEN) ack(type, seq, PFPA_ACK_BAD_LENGTH, PFPA_NO_FIELD);
        else link_status_pending = 1;
        break;
    case PFPA_MSG_WDT_TEST: {
        uint32_t magic = 0;
        if (len != PFPA_WDT_TEST_LEN) { ack(type, seq, PFPA_ACK_BAD_LENGTH, PFPA_NO_FIELD); break; }
        memcpy(&magic, pl, 4);
        if (magic != PFPA_WDT_MAGIC || running || cmd_start) {
            ack(type, seq, PFPA_ACK_BAD_MAGIC, PFPA_NO_FIELD);
            break;
        }
        ack(type, seq, PFPA_ACK_OK, PFPA_NO_FIELD);
        wdt_hang = 1;                   /* loop() stops feeding the watchdog */
        break;
    }
    default:
        /* an unknown host->fw type is reported; a fw->host type (the firmware's own
         * output looped back) is not, or each echo would breed another frame */
        if (type < 0x80) {
            uint8_t e[6] = {PFPA_ERR_UNKNOWN_TYPE, type, 0, 0, 0, 0};
            post(PFPA_MSG_ERROR, e, sizeof e);
        }
        break;
    }
}

/* A flow-table rebuild (a new gamma) takes ~0.13 s of loop() time: between table entries,
 * keep the watchdog fed while the tick advances and keep the telemetry flowing. */
static uint32_t fed_tick;
extern "C" void pfpa_load_progress(void) {
    cli();
    uint32_t t = tick;
    sei();
    if (t != fed_tick) { wdt_reset(); fed_tick = t; }
    pump_tx(0);
}

/* ---- setup and loop --------------------------------------------------------------------- */
void pfpa_setup(void) {
    cli();
    /* valve output low first: duty 0 is the vent end of the command range */
    PORTH &= (uint8_t)~_BV(PH3);
    DDRH |= _BV(PH3);
    DDRA |= _BV(PA0) | _BV(PA1);
    PORTA &= (uint8_t)~_BV(PA0);
    TIMSK0 = 0;                         /* no millis() interrupt */

    /* default parameters (not PARAMS_OK: START needs a host SET_PARAMS) */
    uint8_t def[PFPA_SET_PARAMS_LEN];
    for (uint8_t i = 0; i < PFPA_SP_N_U8; i++) def[i] = PFPA_READ_BYTE(&pfpa_sp_u8_default[i]);
    for (uint8_t i = 0; i < PFPA_SP_N_FLOAT; i++) {
        float v = PFPA_READ_FLOAT(&pfpa_sp_default[i]);
        memcpy(def + PFPA_SP_N_U8 + 4 * i, &v, 4);
    }
    uint8_t field;
    pfpa_cfg_load(&cfgs[0], def, sizeof def, PFPA_PWM_TOP, &field);
    cfg_active = 0;

    /* Timer4: fast PWM, TOP = ICR4, non-inverting OC4A, no prescaler */
    TCCR4A = _BV(COM4A1) | _BV(WGM41);
    TCCR4B = _BV(WGM43) | _BV(WGM42) | _BV(CS40);
    ICR4 = PFPA_PWM_TOP;
    OCR4A = pfpa_valve_counts(&cfgs[0], SAFE_U);

    /* ADC: AVcc reference, /128 (125 kHz), interrupt; one blocking pair to start with */
    DIDR0 = _BV(ADC0D) | _BV(ADC1D);
    ADCSRB = 0;
    for (uint8_t ch = 0; ch < 2; ch++) {
        ADMUX = _BV(REFS0) | ch;
        ADCSRA = _BV(ADEN) | _BV(ADSC) | _BV(ADPS2) | _BV(ADPS1) | _BV(ADPS0);
        while (ADCSRA & _BV(ADSC)) {}
        adc_res[ch] = ADC;
    }
    ADCSRA = _BV(ADEN) | _BV(ADIE) | _BV(ADPS2) | _BV(ADPS1) | _BV(ADPS0);

    /* USART0: 1 Mbaud = 16 MHz / (8 (UBRR + 1)) with U2X, UBRR = 1 */
    UCSR0A = _BV(U2X0);
    UBRR0 = 1;
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);
    UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);

    /* Timer1: CTC, /8, 1 kHz */
    TCCR1A = 0;
    TCCR1B = _BV(WGM12) | _BV(CS11);
    OCR1A = TICK_OCR;
    TCNT1 = 0;
    TIFR1 = _BV(OCF1A);
    TIMSK1 = _BV(OCIE1A);

    if (pfpa_mcusr & _BV(WDRF)) flags |= PFPA_FLAG_WDT_RESET;
    pfpa_decoder_init(&dec);
    wdt_enable(WDTO_250MS);
    sei();
    hello_pending = 1;                  /* the boot HELLO */
}

void pfpa_loop(void) {
    static uint32_t errs_seen;
    cli();
    uint32_t t = tick;
    sei();
    static uint32_t last_pass;
    if (t - last_pass > loop_max_ms) loop_max_ms = t - last_pass;
    last_pass = t;
    if (t != fed_tick && !wdt_hang) {   /* feed only while the tick advances */
        wdt_reset();
        fed_tick = t;
    }
    if (wdt_hang) {                     /* WDT_TEST: keep the tick, starve the watchdog; */
        pump_tx(1);                     /* its ACK goes out, then the line is quiet until */
        return;                         /* the reset (no frame cut by it) */
    }
    /* Bounded: at most RX_PER_PASS bytes per pass and none while a reply could not be
     * queued, so the pass ends and the watchdog is fed whatever arrives; bytes the loop
     * cannot take in time are dropped by the RX interrupt and counted. */
    static uint32_t cand_tick;          /* when the decoder's candidate was last seen to change */
    static uint8_t cand_drops;
    cli();
    uint16_t lost = rx_dropped16;
    rx_dropped16 = 0;
    uint8_t h = rx_head;
    sei();
    if (lost) {
        /* bytes were dropped: what is buffered is cut to pieces (every free slot is refilled
         * by the next byte on the line, so the backlog would be a sample of the stream).
         * Throw the backlog and the decoder's candidate away, counted, so that the frames
         * that follow arrive whole. */
        rx_overflow_bytes += lost;
        rx_flushed_bytes += (uint8_t)(h - rx_tail);
        rx_tail = h;
        pfpa_decoder_abandon(&dec);
    }
    uint8_t room = reply_room(), taken = 0;
    for (uint8_t n = 0; n < RX_PER_PASS && room; n++) {
        /* the TX ring drains ~6 bytes in the time 16 are decoded: keep it fed */
        if ((n & 15) == 15) {
            rx_bytes += taken;
            taken = 0;
            if (tx_feed() && (oq_tail != oq_head || rq_tail != rq_head || hello_pending || link_status_pending))
                pump_tx(0);
        }
        /* complete frames already buffered behind the one handled (a rescan after a
         * damaged frame can expose several) come before new bytes */
        if (dec.ready && pfpa_decoder_next_inline(&dec)) { handle_frame(); room = reply_room(); continue; }
        uint8_t tl = rx_tail, hd = rx_head;
        if (tl == hd) break;
        if (dec.n == 0) {
            /* hunting, nothing buffered: the noise up to the next sync byte is skipped in a
             * tight loop and counted once (pfpa_decoder_push would drop it a byte at a
             * time, ~60 cycles each; this is ~8) */
            uint8_t k = 0;
            while (*(const uint8_t *)(((uint16_t)(uintptr_t)rx_buf & 0xFF00u) | tl) != PFPA_SYNC0) {
                tl++;
                k++;
                if (tl == hd) break;
            }
            if (k) {
                rx_tail = tl;
                rx_bytes += k;
                dec.discarded += k;
                continue;
            }
        }
        uint8_t b = rx_buf[tl];
        rx_tail = (uint8_t)(tl + 1);
        taken++;
        if (pfpa_decoder_push(&dec, b)) {
            rx_bytes += taken;          /* counted before a reply could read the counters */
            taken = 0;
            handle_frame();
            room = reply_room();
        }
    }
    rx_bytes += taken;
    /* A candidate that has not changed for PFPA_FRAME_STALE_TICKS (twice the longest
     * frame's line time) is stale: a false sync in noise, or a frame whose length byte
     * was hit, waiting for bytes that belong to later frames. Abandon its first byte and
     * rescan the rest, so that the frames behind it are found while the host keeps
     * sending (a quiet line is the special case of this). */
    if (dec.n == 0 || dec.ready || dec.drops != cand_drops) { cand_drops = dec.drops; cand_tick = t; }
    else if (t - cand_tick > PFPA_FRAME_STALE_TICKS && reply_room()) {
        if (pfpa_decoder_flush(&dec)) {
            do { handle_frame(); } while (reply_room() && pfpa_decoder_next(&dec));
        }
        cand_drops = dec.drops;
        cand_tick = t;
    }
    pump_tx(0);
    uint32_t errs = dec.crc_errors + dec.length_errors;
    if (errs != errs_seen) { errs_seen = errs; rx_error_seen = 1; }
}
#endif /* __AVR__ */
