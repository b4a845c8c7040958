/* pfpa_control.cpp -- the 1 kHz control algorithm (docs/sampled-data.md), in float.
 *
 * Everything that needs powf, expf, tanf or a division by a constant happens once, in
 * pfpa_cfg_load(), outside the tick. The firmware's tick (table path, model terms per ADC
 * code from model_tables.h) uses only +, *, fused multiply-adds, integer table arithmetic
 * (the sine, the valve duty) and comparisons on the IEEE bits; the formula
 * path (host tests, other models) adds three divisions and one sqrtf (the flow function's
 * unchoked branch goes through a 129-point table built at load time; see
 * docs/firmware.md for its error bound).
 */
#include <math.h>
#include <string.h>
#include "pfpa_control.h"
#include "sine_table.h"
#include "model_tables.h"

#define PI_F 3.14159265358979f
#define INCH_M 0.0254f
#define Q24_TO_UNIT 5.9604644775390625e-08f      /* 2^-24, exact */
#define Q29 536870912.0f                         /* 2^29, exact */
#define Q24_UNIT 16777216L                       /* 2^24: one position code in Q24 */
/* the predict-correct estimator's bounds (Q24 codes; tick_core): the residual below 16
 * codes and the measured step below 31, so that r 8 and every sum fit 32 bits; V and A
 * (v Ts, a Ts^2/2) below 16 codes (0.79 m/s, 1,590 m/s^2 at the default 0.0496 mm) */
#define Q_R_MAX (16L * Q24_UNIT - 1)
#define Q_S_MAX (16L * Q24_UNIT)
#define Q_DX_CODES 31

/* x clamped to [-m, m] */
static inline int32_t clamp_q(int32_t x, int32_t m) { return x > m ? m : (x < -m ? -m : x); }
/* r g for g = q 2^-29 (|g| < 4) and |r| < 2^28: the high word of (8 r) q + 2^31, i.e.
 * rounded, within one unit and without bias (truncation's bias of half a unit would be
 * amplified by the estimator's slow error dynamics, (I - M)^-1, to hundreds of units).
 * From three 16x16-bit products (the AVR's 64-bit multiply and shift cost ~280 cycles):
 * with p = 8 r = ph 2^16 + pl, q = qh 2^16 + ql (ph, qh signed), p q + 2^31 =
 * (ph qh + bh + ch) 2^32 + (bl + cl + (pl ql >> 16) + 2^15) 2^16 + (pl ql mod 2^16) for
 * b = ph ql, c = qh pl; pl ql >> 16 is replaced by its mean over pl, ql / 2 (one multiply
 * less, ~90 cycles per tick; the result then differs from the rounded one by at most one
 * unit, 2^-24 code, either way). */
__attribute__((always_inline)) static inline int32_t mul_q29(int32_t r, int32_t q) {
    int32_t p = r * 8;
    int16_t ph = (int16_t)(p >> 16), qh = (int16_t)(q >> 16);
    uint16_t pl = (uint16_t)p, ql = (uint16_t)q;
    /* an empty asm hides where the halves came from: else avr-gcc merges the products
     * back into four full 32x32-bit multiplies (__mulsi3) */
    __asm__("" : "+r"(ph), "+r"(qh), "+r"(pl), "+r"(ql));
    int32_t b = (int32_t)ph * (int32_t)ql, c = (int32_t)qh * (int32_t)pl;
    uint32_t x = (uint32_t)(uint16_t)b + (uint16_t)c + (ql >> 1) + 0x8000u;
    return (int32_t)ph * qh + (b >> 16) + (c >> 16) + (int32_t)(x >> 16);
}

/* A float is finite iff its exponent bits are not all ones (independent of -ffast-math). */
static uint8_t is_finite_bits(float v) {
    uint32_t u;
    memcpy(&u, &v, sizeof u);
    return (u & 0x7F800000UL) != 0x7F800000UL;
}

/* Sign and magnitude tests on the IEEE bits (no soft-float comparison call: ~60 cycles
 * each on the AVR). Exactly the float comparisons named, NaN included. */
static inline uint32_t fbits(float v) {
    uint32_t u;
    memcpy(&u, &v, sizeof u);
    return u;
}
static inline uint8_t ge_zero(uint32_t b) { return b <= 0x7F800000UL || b == 0x80000000UL; }  /* v >= 0 */
static inline uint8_t gt_zero(uint32_t b) { return (uint32_t)(b - 1u) < 0x7F800000UL; }       /* v > 0 */
static inline uint8_t lt_zero(uint32_t b) { return b > 0x80000000UL && b <= 0xFF800000UL; }   /* v < 0 */
/* |v| > 1 (false for NaN) */
static inline uint8_t abs_gt_one(uint32_t b) {
    uint32_t m = b & 0x7FFFFFFFUL;
    return m > 0x3F800000UL && m <= 0x7F800000UL;
}
static inline uint8_t is_nan_bits(uint32_t b) { return (b & 0x7FFFFFFFUL) > 0x7F800000UL; }
/* min(max(v, -1), 1) with the float semantics (NaN passes through) */
static inline float clamp1(float v) {
    uint32_t b = fbits(v);
    if (abs_gt_one(b)) return (b & 0x80000000UL) ? -1.0f : 1.0f;
    return v;
}

/* 1 - exp(-x) for x >= 0 without cancellation for small x. */
static float one_minus_exp_neg(float x) {
    if (x < 0.05f) {
        /* x - x^2/2 + x^3/6 - x^4/24 + x^5/120: error < x^6/720 < 2e-11 */
        return x * (1.0f - x * (0.5f - x * (1.0f / 6.0f - x * (1.0f / 24.0f - x * (1.0f / 120.0f)))));
    }
    return 1.0f - expf(-x);
}

/* q(d) = (1 - (1-d)^a) / d by its binomial series sum_k coef[k] d^k, coef[0] = a,
 * coef[k] = coef[k-1] (k - a) / (k + 1): all terms positive, so no cancellation as d -> 0
 * (where 1 - powf(1-d, a) would lose digits). */
#define FLOW_Q_TERMS 48
static float flow_q(float d, const float *coef) {
    float dk = 1.0f, sum = coef[0];
    for (uint8_t k = 1; k < FLOW_Q_TERMS; k++) {
        dk *= d;
        float term = coef[k] * dk;
        sum += term;
        if (term < 1e-9f * sum) break;
    }
    return sum;
}

/* Called between table entries during a parameter load (the AVR build feeds the
 * watchdog there, while the tick keeps running). */
__attribute__((weak)) void pfpa_load_progress(void) {}

uint16_t pfpa_cfg_size(void) { return (uint16_t)sizeof(pfpa_cfg_t); }
uint16_t pfpa_state_size(void) { return (uint16_t)sizeof(pfpa_state_t); }

static float sp_float(const uint8_t *payload, uint8_t index) {
    float v;
    memcpy(&v, payload + PFPA_SP_N_U8 + 4u * (index - PFPA_SP_FIRST_FLOAT), sizeof v);
    return v;
}

/* The limits as ADC-code thresholds, so the tick compares integers: both sensor
 * conversions are monotone in the code (x: by the sign of pos_gain; P: increasing), so
 * each limit splits the 1024 codes at one place, found by bisection with the tick's own
 * conversions. pfpa_limit_trip() then equals the float comparisons for every code. */
typedef uint8_t (*code_pred_t)(const pfpa_cfg_t *, uint16_t);
static uint16_t first_code(const pfpa_cfg_t *c, code_pred_t pred) {  /* pred monotone F..T */
    uint16_t lo = 0, hi = PFPA_ADC_CODES;                            /* answer in [lo, hi] */
    while (lo < hi) {
        uint16_t mid = (uint16_t)((lo + hi) / 2);
        if (pred(c, mid)) hi = mid; else lo = (uint16_t)(mid + 1);
    }
    return lo;
}
static uint8_t p_over(const pfpa_cfg_t *c, uint16_t k) { return pfpa_pressure_from_adc(c, k) > c->p_max; }
static uint8_t x_below(const pfpa_cfg_t *c, uint16_t k) { return pfpa_position_from_adc(c, k) < c->x_min; }
static uint8_t x_above(const pfpa_cfg_t *c, uint16_t k) { return pfpa_position_from_adc(c, k) > c->x_max; }
static uint8_t x_not_below(const pfpa_cfg_t *c, uint16_t k) { return !x_below(c, k); }
static uint8_t x_not_above(const pfpa_cfg_t *c, uint16_t k) { return !x_above(c, k); }
static void limits_by_code(pfpa_cfg_t *c) {
    c->cp_over = first_code(c, p_over);
    if (c->pos_gain > 0.0f) {           /* x increasing: below at the low codes */
        c->cx_lo = first_code(c, x_not_below);
        c->cx_hi = first_code(c, x_above);
        c->cx_lo_detail = 0;
        c->cx_hi_detail = 1;
    } else {                            /* decreasing: above at the low codes */
        c->cx_lo = first_code(c, x_not_above);
        c->cx_hi = first_code(c, x_below);
        c->cx_lo_detail = 1;
        c->cx_hi_detail = 0;
    }
}

uint8_t pfpa_limit_trip(const pfpa_cfg_t *c, uint16_t cx, uint16_t cp) {
    if (cp >= c->cp_over) return PFPA_TRIP_OVERPRESSURE;
    /* the pot at a rail (a broken wire, or beyond its travel): whatever the calibration */
    if (cx == 0) return PFPA_TRIP_X_RAIL_LO;
    if (cx >= PFPA_ADC_CODES - 1u) return PFPA_TRIP_X_RAIL_HI;
    if (cx < c->cx_lo) return c->cx_lo_detail ? PFPA_TRIP_X_ABOVE : PFPA_TRIP_X_BELOW;
    if (cx >= c->cx_hi) return c->cx_hi_detail ? PFPA_TRIP_X_ABOVE : PFPA_TRIP_X_BELOW;
    return PFPA_TRIP_NONE;
}

/* pfpa_cfg_load's stages, in its order: the checks, then each block's constants. */

/* Ranges (each field in payload order), then the rules between fields; *r gets the set. */
static uint8_t sp_check(const uint8_t *payload, uint8_t len, uint8_t *field,
                        pfpa_set_params_t *r) {
    if (len != PFPA_SET_PARAMS_LEN) return PFPA_ACK_BAD_LENGTH;
    for (uint8_t i = 0; i < PFPA_SP_N_U8; i++) {
        if (payload[i] < PFPA_READ_BYTE(&pfpa_sp_u8_lo[i]) || payload[i] > PFPA_READ_BYTE(&pfpa_sp_u8_hi[i])) {
            *field = i;
            return PFPA_ACK_OUT_OF_RANGE;
        }
    }
    for (uint8_t i = 0; i < PFPA_SP_N_FLOAT; i++) {
        float v = sp_float(payload, (uint8_t)(PFPA_SP_FIRST_FLOAT + i));
        if (!is_finite_bits(v)) {
            *field = (uint8_t)(PFPA_SP_FIRST_FLOAT + i);
            return PFPA_ACK_NOT_FINITE;
        }
        if (v < PFPA_READ_FLOAT(&pfpa_sp_lo[i]) || v > PFPA_READ_FLOAT(&pfpa_sp_hi[i])) {
            *field = (uint8_t)(PFPA_SP_FIRST_FLOAT + i);
            return PFPA_ACK_OUT_OF_RANGE;
        }
    }
    memcpy(r, payload, sizeof *r);
    /* the rules between fields (generated from protocol.py's RULES) */
    return pfpa_sp_rules(r, field);
}

/* The controller's gains: the SMC's, the PIDSMC action after the filter, the PID law. */
static void load_gains(pfpa_cfg_t *c, const pfpa_set_params_t *r) {
    c->tk.controller = r->controller;
    c->tk.pid_use_filter = r->pid_use_filter;
    c->lam_cubed = r->lam * r->lam * r->lam;
    c->inv_phi = 1.0f / r->phi;
    c->tk.ki_ts = r->ki * PFPA_TS;
    c->tk.kd_inv_ts = r->kd * PFPA_INV_TS;
    c->pid_kp = r->pid_kp;
    c->pid_ki = r->pid_ki;
    c->pid_kd = r->pid_kd;
    c->pid_cd = r->pid_tf / (r->pid_tf + PFPA_TS);
    c->pid_ce = 1.0f / (r->pid_tf + PFPA_TS);
}

/* The command filter: Butterworth, Tustin, pre-warped. */
static void load_filter(pfpa_cfg_t *c, const pfpa_set_params_t *r) {
    c->tk.filter_order = r->filter_order;
    float om = tanf(PI_F * r->filter_fc * PFPA_TS);
    if (r->filter_order == 1) {
        c->tk.fb0 = c->fb1 = om / (1.0f + om);
        c->tk.fa1 = (om - 1.0f) / (om + 1.0f);
        c->fb2 = c->tk.fa2 = 0.0f;
    } else {
        float d = 1.0f + 1.41421356f * om + om * om;
        c->tk.fb0 = om * om / d;
        c->fb1 = 2.0f * c->tk.fb0;
        c->fb2 = c->tk.fb0;
        c->tk.fa1 = 2.0f * (om * om - 1.0f) / d;
        c->tk.fa2 = (1.0f - 1.41421356f * om + om * om) / d;
    }
}

/* The estimator (differences or predict-correct) and its state scales. */
static void load_estimator(pfpa_cfg_t *c, const pfpa_set_params_t *r) {
    float av = one_minus_exp_neg(2.0f * PI_F * r->est_fv * PFPA_TS);
    float aa = one_minus_exp_neg(2.0f * PI_F * r->est_fa * PFPA_TS);
    c->tk.ev1 = 1.0f - av;
    c->tk.ea1 = 1.0f - aa;
    c->tk.estimator = r->estimator;
    /* the gains times 2^29 (|g| < 4 by the SET_PARAMS rules), rounded */
    c->tk.q_c1 = (int32_t)lrintf((r->est_k1 - 1.0f) * Q29);
    c->tk.q_g2 = (int32_t)lrintf(r->est_k2 * PFPA_TS * Q29);
    c->tk.q_g3 = (int32_t)lrintf(r->est_k3 * (0.5f * PFPA_TS * PFPA_TS) * Q29);
    c->tk.code_neg = r->pos_gain < 0.0f;
    c->tk.q_x = fabsf(r->pos_gain) * Q24_TO_UNIT;
    c->tk.q_per_m = 1.0f / c->tk.q_x;
    /* the scaled states (tick_core): differences V = v/ev2, A = a/(ea2 ev2) with
     * ev2 = av/Ts, ea2 = aa/Ts; predict-correct V = v Ts/q_x, A = a Ts^2/(2 q_x) */
    if (r->estimator == 0) {
        c->v_sc = av * PFPA_INV_TS;
        c->a_sc = aa * PFPA_INV_TS * c->v_sc;
    } else {
        c->v_sc = c->tk.q_x * PFPA_INV_TS;
        c->a_sc = 2.0f * c->tk.q_x * PFPA_INV_TS * PFPA_INV_TS;
    }
}

/* The reference, x_d = offset + A sin(w t + phase), by DDS, 64-bit: phase_inc +
 * phase_inc_lo 2^-32 = f Ts 2^32 (f quantised to 1 uHz), so the reference frequency is
 * exact to < 1e-15 Hz and the phase never drifts. */
static void load_reference(pfpa_cfg_t *c, const pfpa_set_params_t *r) {
    uint32_t f_uhz = (uint32_t)(r->traj_freq * 1e6f + 0.5f);
    uint64_t num = (uint64_t)f_uhz << 32;                 /* f_uhz 2^32, < 2^57 */
    c->tk.phase_inc = (uint32_t)(num / 1000000000ULL);
    uint64_t rem = num % 1000000000ULL;                   /* < 1e9 < 2^30 */
    c->tk.phase_inc_lo = (uint32_t)((rem << 32) / 1000000000ULL);
    float turns = r->traj_phase / (2.0f * PI_F);
    turns -= floorf(turns);
    float p0 = turns * 65536.0f;               /* two steps keep 32 bits */
    uint32_t hi = (uint32_t)p0;
    float lo = (p0 - (float)hi) * 65536.0f;
    c->phase0 = (hi << 16) + (uint32_t)(lo + 0.5f);
    /* the tick's sin and cos are integers times 2^24: the amplitudes carry 2^-24 */
    float w = 2.0f * PI_F * r->traj_freq;     /* reference angular frequency [rad/s] */
    float amp_w = r->traj_amp * w, amp_w2 = amp_w * w, amp_w3 = amp_w2 * w;
    c->tk.xoff = r->traj_offset;
    c->tk.amp_q = r->traj_amp * Q24_TO_UNIT;
    c->m_amp_w_q = -(amp_w * Q24_TO_UNIT);
    c->amp_w2_q = amp_w2 * Q24_TO_UNIT;
    c->m_amp_w3_q = -amp_w3 * Q24_TO_UNIT;
}

/* The plant model of the formula path: geometry, mass, stiffness derivative. */
static void load_plant(pfpa_cfg_t *c, const pfpa_set_params_t *r) {
    float c1 = 1.0f / (4.0f * PI_F * r->turns * r->turns);
    c->length0 = r->length0;
    c->c1 = c1;
    c->cb = r->fiber_length * r->fiber_length * c1;
    c->c3 = 3.0f * c1;
    c->k6 = 6.0f * c1;
    c->inv_mass = 1.0f / r->mass;
    c->damping = r->damping;
    c->rt_over_m = r->gas_constant * r->temperature / r->mass;
    const float lam_poly[5] = {PFPA_STIFFNESS_POLY0, PFPA_STIFFNESS_POLY1, PFPA_STIFFNESS_POLY2,
                               PFPA_STIFFNESS_POLY3, PFPA_STIFFNESS_POLY4};
    float inch_pow = 1.0f;
    for (uint8_t i = 0; i < 5; i++) {
        c->dkx[i] = r->stiffness_scale * (float)(i + 1) * lam_poly[i] / inch_pow;
        inch_pow *= INCH_M;
    }
}

/* The valve's flow function; its table is rebuilt only when gamma changes. */
static void load_flow(pfpa_cfg_t *c, const pfpa_set_params_t *r) {
    float g = r->gamma;
    c->p_tank = r->p_tank;
    c->p_atm = r->p_atm;
    c->inv_p_tank = 1.0f / r->p_tank;
    c->cr = powf(2.0f / (g + 1.0f), g / (g - 1.0f));
    float c1 = sqrtf(g / r->gas_constant * powf(2.0f / (g + 1.0f), (g + 1.0f) / (g - 1.0f)));
    float c2 = sqrtf(2.0f * g / (r->gas_constant * (g - 1.0f)));
    float rt = sqrtf(r->temperature);
    c->psi_choked = c1 * r->discharge_coefficient / rt;
    c->psi_unchoked = c2 * r->discharge_coefficient / rt;
    float dmax = 1.0f - c->cr;
    c->psi_inv_step = (float)PFPA_PSI_N / dmax;
    if (c->psi_gamma != g) {        /* the table depends on gamma only */
        float coef[FLOW_Q_TERMS];
        float a = (g - 1.0f) / g;
        coef[0] = a;
        for (uint8_t k = 1; k < FLOW_Q_TERMS; k++)
            coef[k] = coef[k - 1] * ((float)k - a) / (float)(k + 1);
        for (uint16_t i = 0; i <= PFPA_PSI_N; i++) {
            float d = dmax * (float)i / (float)PFPA_PSI_N;
            c->psi_w[i] = powf(1.0f - d, 1.0f / g) * sqrtf(flow_q(d, coef));
            pfpa_load_progress();
        }
        c->psi_gamma = g;
    }
}

/* Sensors, limits (also as code thresholds), the valve's duty; fast: the model and
 * calibration are the compiled tables'. */
static void load_io(pfpa_cfg_t *c, const pfpa_set_params_t *r, const uint8_t *payload,
                    uint16_t pwm_counts) {
    c->x_min = r->x_min;
    c->x_max = r->x_max;
    c->p_max = r->p_max;
    c->hb_ticks = (uint16_t)(r->hb_timeout * 1000.0f + 0.5f);
    c->pos_offset = r->pos_offset;
    c->pos_gain = r->pos_gain;
    /* MPX5700GP, Vout = Vs (0.0012858 p_kPa + 0.04), ratiometric ADC: code/1024 = Vout/Vs */
    c->pres_gain = PFPA_PRES_GAIN;
    c->pres_offset = r->p_atm + r->pres_offset - PFPA_PRES_ZERO;
    c->tk.fast = 1;
    for (uint8_t i = 0; i < PFPA_MODEL_N; i++) {
        float v = sp_float(payload, PFPA_READ_BYTE(&pfpa_model_field[i]));
        float t = PFPA_READ_FLOAT(&pfpa_model_value[i]);
        if (memcmp(&v, &t, sizeof v) != 0) c->tk.fast = 0;
    }
    limits_by_code(c);
    /* the valve's duty in PWM counts, fixed point (pfpa_valve_counts) */
    c->duty_null_q21 = (uint32_t)(r->valve_null * (float)pwm_counts * 2097152.0f + 0.5f);
    c->duty_span_q6 = (uint16_t)(r->valve_span * (float)pwm_counts * 64.0f + 0.5f);
}

/* The SMC law's coefficients: the physical law and the tick's scaled one, which hands the
 * command filter b0 u (law_k_t). Reads the gains, filter, estimator and reference stages. */
static void load_law(pfpa_cfg_t *c, const pfpa_set_params_t *r) {
    float lam = r->lam;
    float lam3 = 3.0f * lam, lam2_3 = 3.0f * lam * lam;
    float kp_over_amax = r->kp / r->valve_area_max;
    float amax_1e6 = r->kp * 1e6f;   /* kp * (A_max * 1e6) / A_max: "full opening" when g <= G_MIN */
    float damp_over_m = r->damping / r->mass;
    float w_traj = 2.0f * PI_F * r->traj_freq;
    uint8_t filtered = c->tk.filter_order != 0 &&
                       (c->tk.controller != PFPA_CTRL_PID || c->tk.pid_use_filter);
    float lim = filtered ? c->tk.fb0 : 1.0f;
    /* the physical law (host API, formula path) */
    law_k_t *u = &c->law_unit;
    u->s1 = lam3;
    u->s0 = lam2_3;
    u->n2 = -lam3;
    u->n1 = -lam2_3;
    u->n0 = -c->lam_cubed;
    u->dm = damp_over_m;
    u->bw = 0.0f;
    u->eta = r->eta;
    u->m_eta = -r->eta;
    u->eta_over_phi = r->eta / r->phi;
    u->phi_bits = fbits(r->phi);     /* phi > 0: |s| >= phi iff |s|'s bits >= these */
    u->k = kp_over_amax;
    u->k_guard = amax_1e6;
    u->lim = 1.0f;
    u->lim_bits = fbits(1.0f);
    /* the tick's: V = v/vsc, A = a/asc, e1/vsc, e2/asc, s/asc, num/vsc with
     * vsc, asc the estimator's state scales (v_sc, a_sc) */
    float vsc = c->v_sc, asc = c->a_sc, w2 = w_traj * w_traj;
    c->inv_a_sc = 1.0f / asc;
    law_k_t *t = &c->tk.law;
    t->s1 = lam3 * vsc / asc;
    t->s0 = lam2_3 / asc;
    t->n2 = -lam3 * asc / vsc;
    t->n1 = w2 - lam2_3;         /* x_d''' = -w^2 x_d' = w^2 (e1 - v): w^2 e1 here, */
    t->bw = -w2;                    /* and -w^2 v with the model term v (b1 P + b0) */
    t->n0 = -c->lam_cubed / vsc;
    t->dm = damp_over_m * asc / vsc;
    t->eta = r->eta / vsc;
    t->m_eta = -t->eta;
    t->eta_over_phi = u->eta_over_phi * asc / vsc;
    t->phi_bits = fbits(r->phi / asc);
    t->k = kp_over_amax * lim * vsc;
    t->k_guard = amax_1e6 * lim;
    t->lim = lim;
    t->lim_bits = fbits(lim);
    c->tk.e1c = c->m_amp_w_q / vsc;
    c->tk.e2c = c->amp_w2_q / asc;
    c->tk.li_c = c->lam_cubed * PFPA_TS / asc;
}

uint8_t pfpa_cfg_load(pfpa_cfg_t *cfg, const uint8_t *payload, uint8_t len, uint16_t pwm_counts,
                      uint8_t *field) {
    *field = PFPA_NO_FIELD;
    pfpa_set_params_t r;
    uint8_t res = sp_check(payload, len, field, &r);
    if (res != PFPA_ACK_OK) return res;
    /* accepted: derive the constants (*cfg is not touched before this point) */
    load_gains(cfg, &r);
    load_filter(cfg, &r);
    load_estimator(cfg, &r);
    load_reference(cfg, &r);
    load_plant(cfg, &r);
    load_flow(cfg, &r);
    load_io(cfg, &r, payload, pwm_counts);
    load_law(cfg, &r);
    return PFPA_ACK_OK;
}

float pfpa_psi(const pfpa_cfg_t *c, float pu, float pd) {
    if (!(pd < pu)) return 0.0f;
    if (pd <= c->cr * pu) return c->psi_choked * pu;
    /* d = 1 - pd/pu, formed from the (exact, pd > pu/2) difference: relative accuracy
     * does not degrade as pd -> pu. Psi = C2 Cf pu/sqrt(T) w(d) sqrt(d). */
    float d = (pu == c->p_tank) ? (pu - pd) * c->inv_p_tank : (pu - pd) / pu;
    float t = d * c->psi_inv_step;
    uint8_t i = (uint8_t)t;                 /* t in [0, N] */
    if (i >= PFPA_PSI_N) i = PFPA_PSI_N - 1;
    float fr = t - (float)i;
    float w0 = c->psi_w[i];
    float w = w0 + fr * (c->psi_w[i + 1] - w0);
    return c->psi_unchoked * pu * w * sqrtf(d);
}

/* f and the common factor A_F R T / (M V) of g. */
static inline void terms_core(const pfpa_cfg_t *c, float x, float v, float a, float p,
                              float *f, float *gbase) {
    float L = c->length0 - x;
    float L2 = L * L;
    float af = c->c3 * L2 - c->cb;
    float inv_v = 1.0f / (L * (c->cb - c->c1 * L2));
    float dkx = c->dkx[0] + x * (c->dkx[1] + x * (c->dkx[2] + x * (c->dkx[3] + x * c->dkx[4])));
    float bracket = v * (c->k6 * L * (p - c->p_atm) + af * af * p * inv_v + dkx) + c->damping * a;
    *f = -bracket * c->inv_mass;
    *gbase = af * c->rt_over_m * inv_v;
}

void pfpa_smc_terms(const pfpa_cfg_t *c, float x, float v, float a, float p,
                    float *f, float *g_fill, float *g_vent) {
    float gb;
    terms_core(c, x, v, a, p, f, &gb);
    *g_fill = gb * pfpa_psi(c, c->p_tank, p);
    *g_vent = gb * pfpa_psi(c, p, c->p_atm);
}

/* min(max(v, -lim), lim) for a positive finite lim given with its bits, on the bits (no
 * soft-float comparison call); NaN passes through, as with the float comparisons. */
static inline float clamp_mag(float v, float lim, uint32_t lim_bits) {
    uint32_t b = fbits(v), m = b & 0x7FFFFFFFUL;
    if (m > lim_bits && m <= 0x7F800000UL) return (b & 0x80000000UL) ? -lim : lim;
    return v;
}

/* The common end of the law once the numerator and the input gain are known
 * (pfpa_blocks.control.controllers.smc_law: clipped to the valve range before the filter, so that a
 * demand beyond the valve cannot wind the filter up). */
static inline float law_finish(const law_k_t *L, float num, float g, uint8_t *guard) {
    if (g > PFPA_G_MIN) {
        *guard = 0;
        return clamp_mag(L->k * num / g, L->lim, L->lim_bits);
    }
    *guard = 1;     /* no authority on this branch: ask for full opening (controllers.G_MIN) */
    return clamp_mag(num > 0.0f ? L->k_guard : (num < 0.0f ? -L->k_guard : 0.0f),
                     L->lim, L->lim_bits);
}

/* The law from the tracking errors e = x - x_d, e1 = v - x_d', e2 = a - x_d'', with the
 * physical coefficient set L (law_unit). The reference's third derivative enters as
 * k3 ph3 (the tick: -A w^3 2^-24 times the Q24 cosine; the host API: 1 times x_d'''), the
 * integral term as li = lam^3 I. Every a + b c is one fmaf: avr-libc's fma keeps the
 * product unrounded for the addition (one rounding and one call instead of two). Model
 * terms from the formulas. */
static float law_formula(const pfpa_cfg_t *c, const law_k_t *L, float x, float v, float a,
                         float p, float e, float e1, float e2, float k3, float ph3, float li,
                         float *s_out, uint8_t *guard) {
    float s = fmaf(L->s1, e1, fmaf(L->s0, e, e2 + li));
    float f, gb;
    terms_core(c, x, v, a, p, &f, &gb);
    float sat = s * c->inv_phi;
    if (sat > 1.0f) sat = 1.0f;
    else if (sat < -1.0f) sat = -1.0f;
    float num = fmaf(L->n0, e, fmaf(L->n1, e1, fmaf(L->n2, e2,
                     fmaf(k3, ph3, -f - L->eta * sat))));
    float g;
    if (num >= 0.0f) g = gb * pfpa_psi(c, c->p_tank, p);   /* fill: Psi(P_tank, P) */
    else g = gb * pfpa_psi(c, p, c->p_atm);                 /* vent: Psi(P, P_atm) */
    *s_out = s;
    return law_finish(L, num, g, guard);
}

float pfpa_smc_law(const pfpa_cfg_t *c, float x, float v, float a, float p,
                   float xd, float xd1, float xd2, float xd3, float int_e,
                   float *s_out, uint8_t *guard) {
    return law_formula(c, &c->law_unit, x, v, a, p, x - xd, v - xd1, a - xd2, 1.0f, xd3,
                       c->lam_cubed * int_e, s_out, guard);
}

/* The same law with the model terms per ADC code (model_tables.h), with the coefficient
 * set L (law_k_t: the physical one for the host API, the tick's scaled one); inlined into
 * the tick (saves ~500 cycles of call and register traffic on the AVR). with_xd3: add the
 * reference's third derivative (the host API; the tick's set has it in bw and n1). */
__attribute__((always_inline)) static inline float law_tab(
        const law_k_t *L, uint16_t cx, uint16_t cp, float v, float a, float p, float e,
        float e1, float e2, uint8_t with_xd3, float xd3, float li, float *s_out, uint8_t *guard) {
    float s = fmaf(L->s1, e1, fmaf(L->s0, e, e2 + li));
    *s_out = s;
    /* eta sat(s/phi): +-eta outside the boundary layer (|s| >= phi, compared on the bits),
     * (eta/phi) s inside: one multiplication at most */
    uint32_t sb = fbits(s);
    float m_eta_sat = (sb & 0x7FFFFFFFUL) >= L->phi_bits ? ((sb & 0x80000000UL) ? L->eta : L->m_eta)
                                                         : -(L->eta_over_phi * s);
    /* num, in an order that lets each error term die early (fewer values held across the
     * float calls); -f = v (b1 P + b0) + (c/M) a, plus bw v (the tick's folded x_d''') */
    float num = fmaf(L->n0, e, fmaf(L->n1, e1, fmaf(L->n2, e2, fmaf(L->dm, a, m_eta_sat))));
    if (with_xd3) num = num + xd3;
    float b1 = PFPA_READ_FLOAT(&pfpa_tab_b1[cx]), b0 = PFPA_READ_FLOAT(&pfpa_tab_b0[cx]);
    num = fmaf(v, fmaf(b1, p, b0 + L->bw), num);
    uint32_t nb = fbits(num);
    /* 1/g = (1/G(x)) (1/Psi(P)), both tabulated (0 where G <= 0 or Psi = 0: there g is
     * not > G_MIN, and per code a nonzero g is always far above G_MIN) */
    float inv_psi = ge_zero(nb) ? PFPA_READ_FLOAT(&pfpa_tab_inv_psi_fill[cp])
                                : PFPA_READ_FLOAT(&pfpa_tab_inv_psi_vent[cp]);
    float inv_g = PFPA_READ_FLOAT(&pfpa_tab_inv_g[cx]) * inv_psi;
    if (gt_zero(fbits(inv_g))) {
        *guard = 0;
        return clamp_mag(L->k * num * inv_g, L->lim, L->lim_bits);
    }
    *guard = 1;
    return clamp_mag(gt_zero(nb) ? L->k_guard : (lt_zero(nb) ? -L->k_guard : 0.0f),
                     L->lim, L->lim_bits);
}

float pfpa_smc_law_tab(const pfpa_cfg_t *c, uint16_t cx, uint16_t cp, float x, float v,
                       float a, float p, float xd, float xd1, float xd2, float xd3,
                       float int_e, float *s_out, uint8_t *guard) {
    /* x = pfpa_tab_x[cx]: the tables hold everything else of x */
    return law_tab(&c->law_unit, cx, cp, v, a, p, x - xd, v - xd1, a - xd2, 1, xd3,
                   c->lam_cubed * int_e, s_out, guard);
}

/* sin and cos at a DDS phase, times 2^24 (sine_table.h): the table entry plus the fraction
 * (the 16 phase bits below the 12-bit index) times the tabulated step, in integers (one
 * 16x16-bit hardware multiply each, where the float multiply-add cost ~250 cycles). The
 * shifts are by whole bytes where possible: at -Os avr-gcc makes a 32-bit shift by n bits
 * a loop of 6n cycles. */
__attribute__((always_inline)) static inline void sincos_q24(uint32_t phase, int32_t *sn_out,
                                                              int32_t *cs_out) {
    uint16_t i = (uint16_t)((uint16_t)(phase >> 16) >> (32 - 16 - PFPA_SINE_BITS));  /* top 12 */
    uint16_t fr = (uint16_t)(phase >> (32 - 16 - PFPA_SINE_BITS));    /* the next 16 bits */
    uint16_t j = (uint16_t)((i + (PFPA_SINE_N / 4)) & (PFPA_SINE_N - 1));
    int16_t di = (int16_t)PFPA_READ_WORD(&pfpa_sine_dq24[i]);
    int16_t dj = (int16_t)PFPA_READ_WORD(&pfpa_sine_dq24[j]);
    /* step x fraction: 2^-40 units; >> 16 (bytes) gives 2^-24 */
    *sn_out = (int32_t)PFPA_READ_DWORD(&pfpa_sine_q24[i]) + (((int32_t)di * fr) >> 16);
    *cs_out = (int32_t)PFPA_READ_DWORD(&pfpa_sine_q24[j]) + (((int32_t)dj * fr) >> 16);
}

void pfpa_sincos(uint32_t phase, float *sn_out, float *cs_out) {
    int32_t sq, cq;
    sincos_q24(phase, &sq, &cq);
    *sn_out = (float)sq * Q24_TO_UNIT;
    *cs_out = (float)cq * Q24_TO_UNIT;
}

void pfpa_reference(const pfpa_cfg_t *c, uint32_t phase, float out[4]) {
    int32_t sq, cq;
    sincos_q24(phase, &sq, &cq);
    float sn = (float)sq, cs = (float)cq;
    out[0] = fmaf(c->tk.amp_q, sn, c->tk.xoff);
    out[1] = -c->m_amp_w_q * cs;
    out[2] = -c->amp_w2_q * sn;
    out[3] = c->m_amp_w3_q * cs;
}

void pfpa_ctl_start(pfpa_state_t *st, const pfpa_cfg_t *cfg) {
    memset(st, 0, sizeof *st);
    st->phase = cfg->phase0;
    /* for pfpa_state_get only: the tick keeps v/v_sc, a/a_sc, s/a_sc, lam^3 I/a_sc and
     * (SMC, PIDSMC) b0 u_law */
    st->v_scale = cfg->v_sc;
    st->a_scale = cfg->a_sc;
    st->i_scale = cfg->a_sc / cfg->lam_cubed;
    st->inv_law_lim = cfg->tk.controller == PFPA_CTRL_PID ? 1.0f : 1.0f / cfg->tk.law.lim;
}

uint32_t pfpa_phase_at(const pfpa_cfg_t *c, uint32_t k) {
    return c->phase0 + k * c->tk.phase_inc + (uint32_t)(((uint64_t)k * c->tk.phase_inc_lo) >> 32);
}

/* tick_core's stages (docs/sampled-data.md steps 2-7), inlined into it (one function on
 * the AVR, as before the split: the same cycles). */
#define TICK_STAGE __attribute__((always_inline)) static inline

/* 2. estimator; x_{-1} = x_0 (x_hat_{-1} = x_0 too), v_{-1} = a_{-1} = 0. The states are
 * kept scaled (V = v/v_sc, A = a/a_sc) so that each update is one fmaf: the law's
 * coefficients carry the scales (law_k_t). *x becomes the position the law sees, *v
 * and *a the scaled states, lc the codes its model terms are read at (codes given). */
TICK_STAGE void tick_estimate(pfpa_state_t *st, const pfpa_tick_k_t *T, float *xp, float p,
                              const uint16_t *codes, float *vp, float *ap, uint16_t lc[2]) {
    float x = *xp;
    if (st->k == 0) {         /* (pfpa_ctl_start zeroed the fixed-point states) */
        st->x_prev = x;
        if (codes) st->cx_prev = codes[0];
        st->v = 0.0f;
        st->a = 0.0f;
    }
    float v, a;
    if (T->estimator == 0) {
        /* cascaded filtered backward differences (sensors.Estimator):
         * v_k = ev1 v_{k-1} + ev2 (x_k - x_{k-1}), a_k = ea1 a_{k-1} + ea2 (v_k - v_{k-1}),
         * on V = v/ev2, A = a/(ea2 ev2); the law sees the measured x */
        v = fmaf(T->ev1, st->v, x - st->x_prev);        /* V */
        a = fmaf(T->ea1, st->a, v - st->v);             /* A */
        st->x_prev = x;
        if (codes) { lc[0] = codes[0]; lc[1] = codes[1]; }
    } else {
        /* predict-correct (sensors.tracker_step): x- = x_hat + V + A, V- = V + 2 A,
         * A- = A; r = x_k - x-; (x_hat, V, A) = (x-, V-, A-) + (k1, k2 Ts, k3 Ts^2/2) r.
         * In fixed point: Q24 position codes signed along x (2^24 = one code), with
         * d = x_hat - x_k = (k1 - 1) r, V = v Ts, A = a Ts^2/2, so that r = (x_k -
         * x_{k-1}) - (d + V + A) is integer adds and the gains three 32x32-bit products
         * (in float the recursion cost ~600 cycles more on the AVR). The law sees x_hat
         * and V, A as floats (their scales are in law_k_t). Bounds: Q_R_MAX etc. */
        int32_t dx;
        if (codes) {
            int16_t dc = (int16_t)(codes[0] - st->cx_prev);
            st->cx_prev = codes[0];
            if (T->code_neg) dc = (int16_t)-dc;
            if (dc > Q_DX_CODES) dc = Q_DX_CODES;
            else if (dc < -Q_DX_CODES) dc = -Q_DX_CODES;
            dx = (int32_t)dc * Q24_UNIT;
        } else {            /* the formula path (host API, other calibrations) */
            float q = (x - st->x_prev) * T->q_per_m;
            const float qmax = (float)Q_DX_CODES * (float)Q24_UNIT;
            dx = (int32_t)lrintf(q > qmax ? qmax : (q < -qmax ? -qmax : q));
        }
        int32_t r = clamp_q(dx - (st->qd + st->qv + st->qa), Q_R_MAX);
        int32_t qa = st->qa;
        st->qd = mul_q29(r, T->q_c1);
        st->qv = clamp_q(st->qv + 2 * qa + mul_q29(r, T->q_g2), Q_S_MAX);
        st->qa = clamp_q(qa + mul_q29(r, T->q_g3), Q_S_MAX);
        st->x_prev = x;
        x = fmaf(T->q_x, (float)st->qd, x);
        v = (float)st->qv;
        a = (float)st->qa;
        if (codes) {
            /* the model tables at the code nearest x_hat */
            int16_t n = (int16_t)((st->qd + Q24_UNIT / 2) >> 24);
            int16_t cxh = (int16_t)(T->code_neg ? codes[0] - n : codes[0] + n);
            lc[0] = cxh < 0 ? 0u : (cxh > (int16_t)(PFPA_ADC_CODES - 1u) ? (uint16_t)(PFPA_ADC_CODES - 1u)
                                                                     : (uint16_t)cxh);
            lc[1] = codes[1];
        }
    }
    st->p = p;                      /* x_prev and p: also the tick's samples, for telemetry */
    st->v = v;
    st->a = a;
    *xp = x;
    *vp = v;
    *ap = a;
}

/* 3. reference at t_k: read from the sine table at the DDS phase every tick (constant
 * time; nothing accumulates, so no re-sync is needed). sn and cs are sin and cos times
 * 2^24; the amplitudes carry the 2^-24. Returns x_d. */
TICK_STAGE float tick_reference(pfpa_state_t *st, const pfpa_tick_k_t *T, float *snp, float *csp) {
    int32_t sq, cq;
    sincos_q24(st->phase, &sq, &cq);
    float sn = (float)sq, cs = (float)cq;
    {
        uint32_t lo = st->phase_lo + T->phase_inc_lo;
        st->phase += T->phase_inc + (lo < st->phase_lo ? 1u : 0u);
        st->phase_lo = lo;
    }
    float xd = fmaf(T->amp_q, sn, T->xoff);         /* x_d = offset + A sin */
    st->xd = xd;
    *snp = sn;
    *csp = cs;
    return xd;
}

/* 4. the SMC law (SMC, PIDSMC), times the filter's b0: from the tables at codes lc, or
 * the formula path (codes NULL). */
TICK_STAGE float tick_smc(pfpa_state_t *st, const pfpa_cfg_t *c, const pfpa_tick_k_t *T, float x,
                          float v, float a, float p, float e, float sn, float cs,
                          const uint16_t *codes, const uint16_t lc[2]) {
    float b0u;
    const law_k_t *L = &T->law;
    float e1 = fmaf(T->e1c, cs, v);             /* (v - A w cos) / v_sc */
    float e2 = fmaf(T->e2c, sn, a);             /* (a + A w^2 sin) / a_sc */
    /* st->li is lam^3 I / a_sc, with I the integral of e (Ts e_k per tick) */
    if (st->k == 0)     /* I_0 such that s_0 = 0 (controllers.integral_for_zero_surface) */
        st->li = -(e2 + L->s1 * e1 + L->s0 * e);
    else
        st->li = fmaf(T->li_c, e, st->li);
    if (codes) {
        b0u = law_tab(L, lc[0], lc[1], v, a, p, e, e1, e2, 0, 0.0f, st->li,
                      &st->s, &st->g_guard);
    } else {    /* the formula path: the physical law on the physical values, times b0 */
        float s_phys;
        b0u = L->lim * law_formula(c, &c->law_unit, x, c->v_sc * v, c->a_sc * a, p, e,
                                   c->v_sc * e1, c->a_sc * e2, c->m_amp_w3_q, cs,
                                   c->a_sc * st->li, &s_phys, &st->g_guard);
        st->s = s_phys * c->inv_a_sc;
    }
    st->u_law = b0u;
    return b0u;
}

/* 4. the PID law (docs/sampled-data.md, PID: filtered derivative, conditional
 * integration), times b0 when it goes through the filter (*use_filter says). */
TICK_STAGE float tick_pid(pfpa_state_t *st, const pfpa_cfg_t *c, const pfpa_tick_k_t *T, float e,
                          uint8_t *use_filter) {
    float ep = -e;
    if (st->k == 0) st->pid_e_prev = ep;
    st->pid_d = c->pid_cd * st->pid_d + c->pid_ce * (ep - st->pid_e_prev);
    float i_new = st->pid_i + PFPA_TS * ep;
    float kpd = c->pid_kp * ep + c->pid_kd * st->pid_d;
    float vv = kpd + c->pid_ki * i_new;
    uint32_t vb = fbits(vv), eb = fbits(ep);
    /* |v| > 1 and e v > 0: e nonzero, not NaN, of the sign of v (|v| > 1: no underflow) */
    if (abs_gt_one(vb) && (eb & 0x7FFFFFFFUL) != 0 && !is_nan_bits(eb) &&
            ((eb ^ vb) & 0x80000000UL) == 0)
        vv = kpd + c->pid_ki * st->pid_i;           /* 4e: hold I */
    else
        st->pid_i = i_new;
    vv = clamp1(vv);
    st->pid_e_prev = ep;
    st->s = 0.0f;
    st->g_guard = 0;
    *use_filter = *use_filter && T->pid_use_filter;
    float b0u = *use_filter ? T->fb0 * vv : vv;
    st->u_law = vv;
    return b0u;
}

/* 5. command filter (Tustin, pre-warped; DF2T, zero initial state; b1 = b0 for the
 * first-order section, b1 = 2 b0 and b2 = b0 for the second-order one) */
TICK_STAGE float tick_filter(pfpa_state_t *st, const pfpa_tick_k_t *T, float b0u, uint8_t use_filter) {
    float u;
    if (use_filter) {
        float y = b0u + st->z1;
        if (T->filter_order == 1) {
            st->z1 = fmaf(-T->fa1, y, b0u);
        } else {
            st->z1 = fmaf(-T->fa1, y, (b0u + b0u) + st->z2);
            st->z2 = fmaf(-T->fa2, y, b0u);
        }
        u = y;
    } else {
        u = b0u;
    }
    st->u_filt = u;
    return u;
}

/* 6. PIDSMC: integral and derivative of the filtered command; 7. saturate. */
TICK_STAGE float tick_output(pfpa_state_t *st, const pfpa_tick_k_t *T, float u) {
    if (T->controller == PFPA_CTRL_PIDSMC) {
        st->j_sum += u;
        float uo = fmaf(T->ki_ts, st->j_sum, fmaf(T->kd_inv_ts, u - st->uf_prev, u));
        st->uf_prev = u;
        u = uo;
    }
    st->saturated = 0;
    {
        uint32_t ub = fbits(u), um = ub & 0x7FFFFFFFUL;
        if (um > 0x3F800000UL) {            /* |u| > 1, or NaN (cannot pass: vent) */
            u = (um > 0x7F800000UL || (ub & 0x80000000UL)) ? -1.0f : 1.0f;
            st->saturated = 1;
        }
    }
    st->u = u;
    return u;
}

/* Steps 2-7. codes: NULL (model terms from the formulas) or {cx, cp} (from the tables). */
TICK_STAGE float tick_core(
        pfpa_state_t *st, const pfpa_cfg_t *c, const pfpa_tick_k_t *T, float x, float p,
        const uint16_t *codes) {
    float v, a, sn, cs;
    uint16_t lc[2];                 /* the codes the law's model terms are read at */
    tick_estimate(st, T, &x, p, codes, &v, &a, lc);
    float xd = tick_reference(st, T, &sn, &cs);
    float e = x - xd;
    /* 4. control law. b0u: the command times the filter's b0 (the filter's input term) */
    uint8_t use_filter = T->filter_order != 0;
    float b0u = T->controller != PFPA_CTRL_PID
        ? tick_smc(st, c, T, x, v, a, p, e, sn, cs, codes, lc)
        : tick_pid(st, c, T, e, &use_filter);
    float u = tick_filter(st, T, b0u, use_filter);
    u = tick_output(st, T, u);
    st->k++;
    return u;
}

/* noinline: kept out of pfpa_ctl_tick_codes, whose table path the control interrupt runs */
__attribute__((noinline)) float pfpa_ctl_tick(pfpa_state_t *st, const pfpa_cfg_t *c, float x, float p) {
    return tick_core(st, c, &c->tk, x, p, 0);
}

__attribute__((always_inline)) static inline float tick_codes(
        pfpa_state_t *st, const pfpa_cfg_t *c, const pfpa_tick_k_t *T, uint16_t cx, uint16_t cp) {
    if (T->fast) {
        uint16_t codes[2] = {(uint16_t)(cx & 1023u), (uint16_t)(cp & 1023u)};
        return tick_core(st, c, T, PFPA_READ_FLOAT(&pfpa_tab_x[codes[0]]),
                         PFPA_READ_FLOAT(&pfpa_tab_p[codes[1]]), codes);
    }
    return pfpa_ctl_tick(st, c, pfpa_position_from_adc(c, cx), pfpa_pressure_from_adc(c, cp));
}

float pfpa_ctl_tick_codes(pfpa_state_t *st, const pfpa_cfg_t *c, uint16_t cx, uint16_t cp) {
    return tick_codes(st, c, &c->tk, cx, cp);
}

/* The firmware's controller state and the running set's tick constants, at fixed
 * addresses: the interrupt's tick reaches them with absolute loads and stores instead of
 * through pointer registers (~160 cycles per tick saved on the AVR). */
pfpa_state_t pfpa_fw_state;
pfpa_tick_k_t pfpa_fw_tick;

float pfpa_fw_tick_codes(const pfpa_cfg_t *c, uint16_t cx, uint16_t cp) {
    return tick_codes(&pfpa_fw_state, c, &pfpa_fw_tick, cx, cp);
}

float pfpa_position_from_adc(const pfpa_cfg_t *c, uint16_t code) {
    if (c->tk.fast) return PFPA_READ_FLOAT(&pfpa_tab_x[code & 1023u]);
    return c->pos_offset + c->pos_gain * ((float)code + 0.5f);
}

float pfpa_pressure_from_adc(const pfpa_cfg_t *c, uint16_t code) {
    if (c->tk.fast) return PFPA_READ_FLOAT(&pfpa_tab_p[code & 1023u]);
    return c->pres_offset + c->pres_gain * ((float)code + 0.5f);
}

uint16_t pfpa_valve_counts(const pfpa_cfg_t *c, float u) {
    /* duty = round(null + span u) in PWM counts, in integers (the float multiply, add and
     * conversion cost ~300 cycles): |u| <= 1 (the tick saturates it) to 2^-15 units from its
     * IEEE bits, span in 2^-6 counts, null in 2^-21 counts, so the product fits 32 bits and
     * the duty is within 0.05 counts of the exact value. null - span >= 0 and null + span
     * <= 1 are checked at load; NaN (the tick never gives it: step 7 vents) vents too. */
    /* the IEEE bytes (little-endian), so that no 32-bit shift is needed (at -Os avr-gcc
     * makes each a loop of 6 cycles per bit) */
    uint8_t by[4];
    memcpy(by, &u, sizeof by);
    uint8_t neg = by[3] & 0x80u;
    uint8_t ex = (uint8_t)((uint8_t)(by[3] << 1) | (by[2] >> 7));   /* biased exponent */
    uint16_t mag;                                       /* |u| 2^15, truncated */
    if (ex == 0xFFu && ((by[2] & 0x7Fu) | by[1] | by[0])) { mag = 32768u; neg = 1; }   /* NaN */
    else if (ex >= 127) mag = 32768u;                   /* |u| >= 1 */
    else if (ex < 127 - 15) mag = 0;                    /* |u| < 2^-15 */
    else {
        uint16_t m = (uint16_t)(((uint16_t)(by[2] | 0x80u) << 8) | by[1]);  /* 1.mantissa, top 16 */
        mag = (uint16_t)(m >> (uint8_t)(127 - ex));
    }
    uint32_t d = (uint32_t)c->duty_span_q6 * mag;       /* 16 x 16 -> 32 bits, 2^-21 counts */
    uint32_t q = neg ? (d >= c->duty_null_q21 ? 0 : c->duty_null_q21 - d) : c->duty_null_q21 + d;
    q += 1UL << 20;                                     /* round to the nearest count */
    return (uint16_t)((uint16_t)(q >> 16) >> 5);
}

/* ---- host-test accessors (tiny; also compiled for the AVR, where nothing calls them) ---- */
void pfpa_state_get(const pfpa_state_t *st, float out[10]) {
    out[0] = st->v * st->v_scale; out[1] = st->a * st->a_scale; out[2] = st->xd; out[3] = st->u_law * st->inv_law_lim; out[4] = st->u_filt;
    out[5] = st->u; out[6] = st->s * st->a_scale; out[7] = st->li * st->i_scale; out[8] = (float)st->k;
    out[9] = (float)st->g_guard;
}

float pfpa_table_value(uint8_t which, uint16_t code) {
    code &= 1023u;
    switch (which) {
    case 0: return PFPA_READ_FLOAT(&pfpa_tab_x[code]);
    case 1: return PFPA_READ_FLOAT(&pfpa_tab_p[code]);
    case 2: return PFPA_READ_FLOAT(&pfpa_tab_b1[code]);
    case 3: return PFPA_READ_FLOAT(&pfpa_tab_b0[code]);
    case 4: return PFPA_READ_FLOAT(&pfpa_tab_inv_g[code]);
    case 5: return PFPA_READ_FLOAT(&pfpa_tab_inv_psi_fill[code]);
    case 6: return PFPA_READ_FLOAT(&pfpa_tab_inv_psi_vent[code]);
    default: return 0.0f;
    }
}

uint8_t pfpa_cfg_fast(const pfpa_cfg_t *cfg) { return cfg->tk.fast; }
uint16_t pfpa_cfg_hb_ticks(const pfpa_cfg_t *cfg) { return cfg->hb_ticks; }
