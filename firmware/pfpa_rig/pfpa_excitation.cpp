/* pfpa_excitation.cpp -- see pfpa_excitation.h. */
#include <math.h>
#include <string.h>
#include "pfpa_excitation.h"
#include "pfpa_control.h"

uint16_t pfpa_exc_size(void) { return (uint16_t)sizeof(pfpa_exc_t); }

uint8_t pfpa_exc_load(pfpa_exc_t *exc, const uint8_t *payload, uint8_t len, uint8_t *field) {
    *field = PFPA_NO_FIELD;
    if (len != PFPA_SET_EXCITATION_LEN) return PFPA_ACK_BAD_LENGTH;
    /* packed: alignment 1, so the payload is read in place */
    uint8_t res = pfpa_exc_check((const pfpa_set_excitation_t *)payload, field);
    if (res == PFPA_ACK_OK) memcpy(&exc->prog, payload, sizeof exc->prog);
    return res;
}

void pfpa_exc_start(pfpa_exc_t *exc) {
    const pfpa_set_excitation_t *p = &exc->prog;
    exc->k = 0;
    exc->count = 0;
    exc->index = 0;
    exc->lfsr = p->exc_prbs_seed;
    exc->mask = pfpa_lfsr_mask(p->exc_prbs_order);
    /* phi_k = a k + b k^2 (mod 2^64): phi_0 = 0, phi_1 - phi_0 = a + b, each next step 2 b
     * more (the unsigned sums wrap exactly as the modulus does) */
    exc->phase = 0;
    exc->inc = p->exc_chirp_a + (uint64_t)p->exc_chirp_b;
    exc->inc_step = 2u * (uint64_t)p->exc_chirp_b;
}

/* One step of the Fibonacci register of excitation.lfsr_bits: the parity of the tapped
 * bits enters at the top. */
static uint16_t lfsr_step(uint16_t s, uint16_t mask, uint8_t order) {
    uint16_t t = (uint16_t)(s & mask);
    uint8_t fb = 0;
    while (t) { fb ^= 1u; t = (uint16_t)(t & (t - 1u)); }
    return (uint16_t)((s >> 1) | ((uint16_t)fb << (order - 1u)));
}

float pfpa_exc_tick(pfpa_exc_t *e) {
    const pfpa_set_excitation_t *p = &e->prog;
    float u;
    switch (p->exc_kind) {
    case PFPA_EXC_SQUARE:
        u = p->exc_level[e->index];
        if (++e->count == p->exc_hold_ticks) { e->count = 0; e->index ^= 1u; }
        break;
    case PFPA_EXC_STAIRCASE:
        u = p->exc_level[e->index];
        /* the last level is held after the end */
        if ((uint8_t)(e->index + 1u) < p->exc_n_levels && ++e->count == p->exc_dwell[e->index]) {
            e->count = 0;
            e->index++;
        }
        break;
    case PFPA_EXC_PRBS:
        u = p->exc_level[(e->lfsr & 1u) ? 0 : 1];
        if (++e->count == p->exc_hold_ticks) {
            e->count = 0;
            e->lfsr = lfsr_step(e->lfsr, e->mask, p->exc_prbs_order);
        }
        break;
    default: /* PFPA_EXC_CHIRP */
        if (e->k < p->exc_hold_ticks) {
            float sn, cs;
            pfpa_sincos((uint32_t)(e->phase >> 32), &sn, &cs);
            u = p->exc_offset + p->exc_amplitude * sn;
            e->phase += e->inc;
            e->inc += e->inc_step;
        } else {
            u = p->exc_offset;
        }
        break;
    }
    e->k++;
    return u;
}
