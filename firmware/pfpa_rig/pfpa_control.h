/* pfpa_control.h -- the 1 kHz control algorithm of docs/sampled-data.md, in float.
 *
 * Plain C++ (no AVR headers): the same file builds for the ATmega2560 and, as a shared
 * library, for the host tests that compare it with pfpa_blocks.control.controllers.
 * SI units inside: m, m/s, Pa absolute, s. The command u is the valve aperture
 * normalised to A_max, saturated to [-1, 1] at the end of the tick.
 */
#ifndef PFPA_CONTROL_H
#define PFPA_CONTROL_H

#include <stdint.h>
#include "protocol_gen.h"

#define PFPA_TS 1.0e-3f             /* tick period [s] */
#define PFPA_INV_TS 1000.0f
#define PFPA_PSI_N 128              /* intervals of the unchoked flow-function table */
#define PFPA_SINE_BITS 12           /* 4096-point sine table for the reference */

#ifdef __cplusplus
extern "C" {
#endif

/* The coefficients of the table-path law (pfpa_control.cpp, law_tab), one set per use:
 *   s   = e2 + s1 e1 + s0 e + li
 *   num = v (b1(x) P + b0(x) + bw) + dm a + n2 e2 + n1 e1 + n0 e [+ x_d'''] - eta sat(s/phi)
 *   u   = clip(k num (1/g), -lim, lim), or +-k_guard clipped alike when g has no authority.
 * law_unit: the physical law of pfpa_blocks.control.controllers (s1 = 3 lam, s0 = 3 lam^2,
 * n2 = -3 lam, n1 = -3 lam^2, n0 = -lam^3, dm = c/M, bw = 0, k = kp/A_max, lim = 1).
 * law_tick: the same law on the tick's scaled quantities (v/v_sc, a/a_sc, e1/v_sc,
 * e2/a_sc, s/a_sc, num/v_sc with v_sc, a_sc the estimator's state scales, see tick_core,
 * so that the estimator needs no multiplication by them), with x_d''' = -w^2 x_d' folded into bw and n1 (the reference is a
 * sinusoid) and lim = the command filter's b0 (the law hands the filter b0 u). */
typedef struct {
    float s1, s0, n2, n1, n0, dm, bw;
    float eta, m_eta, eta_over_phi; /* eta, -eta, eta / phi (scaled alike) */
    uint32_t phi_bits;              /* the IEEE bits of phi (> 0; scaled alike) */
    float k, k_guard, lim;
    uint32_t lim_bits;
} law_k_t;

/* The constants the tick reads (the table path reads no other field of pfpa_cfg_t), in
 * one block: the firmware copies the running set's block to a fixed address at START
 * (pfpa_fw_tick), so that the interrupt addresses it directly. */
typedef struct {
    law_k_t law;                    /* the tick's (scaled) law */
    float ev1, ea1;                 /* differences, on the scaled states (see tick_core) */
    int32_t q_c1, q_g2, q_g3;       /* predict-correct: k1 - 1, k2 Ts, k3 Ts^2/2, times 2^29 */
    float q_x;                      /* |pos_gain| 2^-24: metres per unit of its Q24 states */
    float q_per_m;                  /* 2^24 / |pos_gain| (the formula path's x to Q24) */
    float e1c, e2c;                 /* e1/v_sc = V + e1c cos_q24, e2/a_sc = A + e2c sin_q24 */
    float li_c;                     /* lam^3 Ts / a_sc: the scaled integral's increment per e */
    float ki_ts, kd_inv_ts;         /* PIDSMC after the filter: Ki Ts, Kd / Ts */
    float fb0, fa1, fa2;            /* command filter (first order uses fb0 and fa1) */
    /* reference: offset, A 2^-24 (the tick's sin and cos are Q24) */
    float xoff, amp_q;
    uint32_t phase_inc;             /* DDS phase increment, 2^32 = one period */
    uint32_t phase_inc_lo;          /* its fractional part, 2^-32 units */
    uint8_t controller, filter_order, fast, pid_use_filter;
    uint8_t estimator;              /* SET_PARAMS estimator: 0 differences, else predict-correct */
    uint8_t code_neg;               /* pos_gain < 0: the codes count against x */
    /* fast: 1 when model and calibration equal the compiled tables (model_tables.h) */
} pfpa_tick_k_t;

/* A validated parameter set plus the constants derived from it (computed once, outside
 * the tick, so that the tick only multiplies and adds). */
typedef struct {
    /* the fields the tick reads most come first: the AVR reaches offsets 0..63 from a
     * pointer register directly (ldd), farther ones cost extra address arithmetic */
    pfpa_tick_k_t tk;               /* what the tick reads */
    float v_sc, a_sc;               /* v = v_sc V, a = a_sc A (the estimator's state scales) */
    float inv_a_sc;
    law_k_t law_unit;               /* the physical law (host API, formula path) */
    float lam_cubed;                /* lam^3 */
    /* reference: -A w, A w^2, -A w^3, each times 2^-24 (the tick's sin and cos are Q24) */
    float m_amp_w_q, amp_w2_q, m_amp_w3_q;
    uint32_t phase0;                /* DDS phase at START, 2^32 = one period */
    /* valve and limits */
    uint32_t duty_null_q21;         /* valve null, PWM counts times 2^21 */
    uint16_t duty_span_q6;          /* valve span, PWM counts times 2^6 */
    float x_min, x_max, p_max;
    uint16_t cp_over, cx_lo, cx_hi;  /* the limits as code thresholds (pfpa_limit_trip) */
    uint8_t cx_lo_detail, cx_hi_detail;
    uint16_t hb_ticks;
    /* SMC, rest */
    float inv_phi;
    /* PID */
    float pid_kp, pid_ki, pid_kd, pid_cd, pid_ce;
    /* second-order filter coefficients */
    float fb1, fb2;
    /* plant model (formula path) */
    float length0, cb, c1, c3, k6;  /* V = L (cb - c1 L^2); A_F = c3 L^2 - cb; dA_F/dL = k6 L */
    float inv_mass, damping, rt_over_m;
    float dkx[5];                   /* d(k(x) x)/dx = sum dkx[i] x^i  (x in m) */
    float p_tank, p_atm, inv_p_tank, cr;
    float psi_choked;               /* C1 Cf / sqrt(T) */
    float psi_unchoked;             /* C2 Cf / sqrt(T) */
    float psi_inv_step;
    float psi_gamma;                /* gamma the table was built for (0: none) */
    float psi_w[PFPA_PSI_N + 1];    /* w(d) = (1-d)^(1/gamma) sqrt((1-(1-d)^((gamma-1)/gamma))/d) */
    /* sensors */
    float pos_offset, pos_gain, pres_gain, pres_offset;
} pfpa_cfg_t;

/* Controller state (reset by pfpa_ctl_start); hot fields first, as above. */
typedef struct {
    uint32_t k;                     /* ticks since START */
    float x_prev, v, a;             /* estimator, scaled: v/v_sc and a/a_sc (x_prev: last x) */
    int32_t qd, qv, qa;             /* predict-correct, Q24 codes: x_hat - x, v Ts, a Ts^2/2 */
    uint16_t cx_prev;               /* predict-correct: the last position code */
    float li;                       /* SMC integral term lam^3 I / a_sc (I: integral of e) */
    float z1;                       /* filter state */
    float uf_prev, j_sum;           /* PIDSMC: previous filtered command, sum of u_f */
    uint32_t phase;                 /* DDS phase of t_k */
    uint32_t phase_lo;              /* its fraction */
    float xd, u, p;                 /* outputs of the last tick, and its P */
    uint8_t saturated, g_guard;
    float z2;                       /* second-order filter state */
    float pid_i, pid_d, pid_e_prev; /* PID */
    float u_law, u_filt, s;         /* for tests and logging (u_law: times b0 for SMC/PIDSMC,
                                     * s: divided by a_sc) */
    float v_scale, a_scale, i_scale, inv_law_lim;   /* for pfpa_state_get */
} pfpa_state_t;

/* Validate a SET_PARAMS payload and, only if it is acceptable, fill *cfg.
 * Returns PFPA_ACK_OK or the rejection reason; *field gets the offending field index
 * (PFPA_NO_FIELD when none). On rejection *cfg is not touched. pwm_counts is the PWM TOP
 * (PFPA_PWM_TOP: the counts of duty 1.0, duty = OCR / TOP as pfpa_valve_counts rounds it). */
uint8_t pfpa_cfg_load(pfpa_cfg_t *cfg, const uint8_t *payload, uint8_t len, uint16_t pwm_counts,
                      uint8_t *field);

/* A copy of a loaded cfg keeps its table: pass an all-zero *cfg to force a rebuild. */

/* Model terms of x''' = f + g A_v (pfpa_blocks.control.controllers.smc_terms). */
void pfpa_smc_terms(const pfpa_cfg_t *cfg, float x, float v, float a, float p,
                    float *f, float *g_fill, float *g_vent);

/* Area-normalised mass flux Psi(p_up, p_down) [kg/(s m^2)]; table for the unchoked branch. */
float pfpa_psi(const pfpa_cfg_t *cfg, float p_up, float p_down);

/* The SMC law, u = clip(kp A_v / A_max, -1, 1) (pfpa_blocks.control.controllers.smc_law); *s gets
 * the sliding surface, *guard 1 when |g| <= G_MIN. Model terms from the formulas. */
float pfpa_smc_law(const pfpa_cfg_t *cfg, float x, float v, float a, float p,
                   float xd, float xd1, float xd2, float xd3, float int_e,
                   float *s, uint8_t *guard);
/* The same law with the model terms read from model_tables.h at ADC codes (cx, cp); x and
 * p must be the tabulated pfpa_tab_x[cx], pfpa_tab_p[cp]. */
float pfpa_smc_law_tab(const pfpa_cfg_t *cfg, uint16_t cx, uint16_t cp, float x, float v,
                       float a, float p, float xd, float xd1, float xd2, float xd3,
                       float int_e, float *s, uint8_t *guard);

/* Reference at DDS phase: x_d and its first three derivatives (table interpolation). */
void pfpa_reference(const pfpa_cfg_t *cfg, uint32_t phase, float out[4]);
/* The DDS phase of tick k after START (exactly what the tick accumulates). */
uint32_t pfpa_phase_at(const pfpa_cfg_t *cfg, uint32_t k);
/* sin and cos of a DDS phase (4096-point table, linear interpolation). */
void pfpa_sincos(uint32_t phase, float *sn, float *cs);

/* START: zero the controller state (k = 0). */
void pfpa_ctl_start(pfpa_state_t *st, const pfpa_cfg_t *cfg);

/* One tick, steps 2-7 of docs/sampled-data.md, from the sampled x [m] and P [Pa].
 * Returns the saturated command u in [-1, 1]. */
float pfpa_ctl_tick(pfpa_state_t *st, const pfpa_cfg_t *cfg, float x, float p);
/* The firmware's tick: from ADC codes (cfg->fast: model terms from the tables). */
float pfpa_ctl_tick_codes(pfpa_state_t *st, const pfpa_cfg_t *cfg, uint16_t cx, uint16_t cp);

/* The firmware's tick: pfpa_ctl_tick_codes on the state pfpa_fw_state with the tick
 * constants pfpa_fw_tick (globals, so that the AVR addresses them directly). The caller
 * copies cfg->tk to pfpa_fw_tick before START and leaves both alone while running. */
extern pfpa_state_t pfpa_fw_state;
extern pfpa_tick_k_t pfpa_fw_tick;
float pfpa_fw_tick_codes(const pfpa_cfg_t *cfg, uint16_t cx, uint16_t cp);

/* Sensor conversions from 10-bit ADC codes (read back at mid-code, code + 0.5). */
float pfpa_position_from_adc(const pfpa_cfg_t *cfg, uint16_t code);
float pfpa_pressure_from_adc(const pfpa_cfg_t *cfg, uint16_t code);
/* The tick's limit checks on the ADC codes, equal to the float comparisons of the
 * converted values in the order P > p_max, (position code 0, code 1023,) x < x_min,
 * x > x_max. */
#define PFPA_ADC_CODES 1024u
#define PFPA_TRIP_NONE 0
#define PFPA_TRIP_OVERPRESSURE 1
#define PFPA_TRIP_X_BELOW 2
#define PFPA_TRIP_X_ABOVE 3
#define PFPA_TRIP_X_RAIL_LO 4       /* position code 0 (ERROR POS_RANGE detail 2) */
#define PFPA_TRIP_X_RAIL_HI 5       /* position code 1023 (detail 3) */
uint8_t pfpa_limit_trip(const pfpa_cfg_t *cfg, uint16_t cx, uint16_t cp);

/* PWM compare value for a (saturated) command. */
uint16_t pfpa_valve_counts(const pfpa_cfg_t *cfg, float u);

/* Hook called between flow-table entries during a load (weak, empty by default). */
void pfpa_load_progress(void);

/* Host-test helpers. */
void pfpa_state_get(const pfpa_state_t *st, float out[10]);  /* v a xd u_law u_filt u s int_e k guard */
float pfpa_table_value(uint8_t which, uint16_t code);        /* 0 x 1 p 2 b1 3 b0 4 1/G 5 1/Psi_fill 6 1/Psi_vent */
uint8_t pfpa_cfg_fast(const pfpa_cfg_t *cfg);
uint16_t pfpa_cfg_hb_ticks(const pfpa_cfg_t *cfg);
uint16_t pfpa_cfg_size(void);
uint16_t pfpa_state_size(void);

#ifdef __cplusplus
}
#endif

#endif /* PFPA_CONTROL_H */
