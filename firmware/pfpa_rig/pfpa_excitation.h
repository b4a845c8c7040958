/* pfpa_excitation.h -- the OPEN mode's valve command: the SET_EXCITATION program of
 * pfpa_blocks.sim.excitation, generated tick by tick from integers (tick counts, the PRBS
 * register, the chirp's phase), so that it equals float32(program.commands(n)) exactly
 * for the square wave, staircase and PRBS, and to the sine table's error for the chirp
 * (docs/protocol.md, Open loop). Plain C++: builds for the AVR and the host tests. */
#ifndef PFPA_EXCITATION_H
#define PFPA_EXCITATION_H

#include <stdint.h>
#include "protocol_gen.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef struct {
    pfpa_set_excitation_t prog;     /* the validated program, as received */
    uint64_t phase, inc, inc_step;  /* chirp: phi_k, phi_k+1 - phi_k, 2 b [2^-64 cycles] */
    uint32_t k;                     /* ticks since START */
    uint32_t count;                 /* ticks into the current hold, dwell or bit */
    uint16_t lfsr, mask;            /* PRBS: the register and its feedback taps */
    uint8_t index;                  /* square: 0 high, 1 low; staircase: the level */
} pfpa_exc_t;

/* Validate a SET_EXCITATION payload (pfpa_exc_check: ranges, then the rules) and, only if
 * it is acceptable, keep it in *exc. Returns PFPA_ACK_OK or the reason; *field gets the
 * offending field's index (PFPA_NO_FIELD when none). */
uint8_t pfpa_exc_load(pfpa_exc_t *exc, const uint8_t *payload, uint8_t len, uint8_t *field);
/* START: the program from its tick 0. */
void pfpa_exc_start(pfpa_exc_t *exc);
/* The command of the current tick k, in [-1, 1]; then k + 1. */
float pfpa_exc_tick(pfpa_exc_t *exc);
uint16_t pfpa_exc_size(void);

#ifdef __cplusplus
}
#endif
#endif
