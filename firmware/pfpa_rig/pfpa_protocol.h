/* pfpa_protocol.h -- frames of docs/protocol.md: CRC-16/CCITT-FALSE, encoder, and the
 * streaming decoder (the same algorithm as pfpa_blocks.rig.protocol.StreamDecoder).
 * Plain C++, builds for the AVR and the host. */
#ifndef PFPA_PROTOCOL_H
#define PFPA_PROTOCOL_H

#include <stdint.h>
#include "protocol_gen.h"

#define PFPA_FRAME_MAX (PFPA_HEADER_LEN + PFPA_MAX_PAYLOAD + PFPA_CRC_LEN)

#ifdef __cplusplus
extern "C" {
#endif

/* CRC-16/CCITT-FALSE: pfpa_crc16_update (protocol_gen.h, a byte-table lookup), seeded
 * with 0xFFFF. The simavr harness checks it with its own bitwise CRC. */
uint16_t pfpa_crc16(const uint8_t *data, uint16_t n);

/* Write a complete frame into out (PFPA_FRAME_MAX bytes); returns its length, 0 if the
 * payload is too long. */
uint16_t pfpa_frame_encode(uint8_t type, uint16_t seq, const uint8_t *payload, uint8_t len,
                           uint8_t *out);

/* The candidate is buf[start .. start + n): dropping bytes from its front moves start
 * (no copy); the bytes are moved back to buf[0] only when an append reaches the end of
 * buf, at most once per 64 bytes appended (and what moves is only the unfinished
 * candidate, usually a few bytes). */
#define PFPA_DECODER_CAP (PFPA_FRAME_MAX + 64)
typedef struct {
    /* the counters first: the AVR reaches offsets 0..63 from a pointer directly */
    uint16_t start;             /* the candidate's first byte */
    uint16_t n;                 /* bytes buffered; buf[start] is a candidate sync */
    uint8_t ready;              /* 1: the candidate is a complete, CRC-checked frame */
    uint16_t frame_len;
    uint16_t need;              /* the candidate's whole length once its header is in
                                 * (0: not known): until then a new byte only waits */
    uint8_t drops;              /* +1 whenever bytes leave the candidate's front (the
                                 * candidate changed): the loop's staleness clock */
    uint32_t discarded, length_errors, crc_errors;
    uint8_t buf[PFPA_DECODER_CAP];
} pfpa_decoder_t;

void pfpa_decoder_init(pfpa_decoder_t *d);
/* Feed one byte. Returns 1 when a frame is complete: read it with the accessors below
 * before the next call. */
uint8_t pfpa_decoder_feed(pfpa_decoder_t *d, uint8_t byte);
/* pfpa_decoder_feed with its common case inline: a byte inside a candidate whose header
 * is in (the loop's per-byte cost at line rate). */
static inline uint8_t pfpa_decoder_push(pfpa_decoder_t *d, uint8_t byte) {
    /* hunting, nothing buffered (then start is 0): what pfpa_decoder_feed would do, without
     * the call: noise is dropped and counted, the first sync byte starts a candidate */
    if (d->n == 0) {
        if (byte != PFPA_SYNC0) { d->discarded++; return 0; }
        d->buf[0] = byte;
        d->n = 1;
        return 0;
    }
    uint16_t at = (uint16_t)(d->start + d->n);
    if (!d->ready && at < PFPA_DECODER_CAP) {
        if ((uint16_t)(d->n + 1) < d->need) {
            /* the length byte: a frame's whole length is known from here (a length above
             * PFPA_MAX_PAYLOAD takes the full path, which counts it once the header is in) */
            if (d->n == 3 && byte <= PFPA_MAX_PAYLOAD)
                d->need = (uint16_t)(PFPA_HEADER_LEN + byte + PFPA_CRC_LEN);
            d->buf[at] = byte;
            d->n++;
            return 0;
        }
        if (d->n == 1 && byte == PFPA_SYNC1) {   /* the sync is in: wait for the header */
            d->buf[at] = byte;
            d->n = 2;
            d->need = PFPA_HEADER_LEN;
            return 0;
        }
    }
    return pfpa_decoder_feed(d, byte);
}
static inline const uint8_t *pfpa_frame(const pfpa_decoder_t *d) { return d->buf + d->start; }
static inline uint8_t pfpa_frame_type(const pfpa_decoder_t *d) { return pfpa_frame(d)[2]; }
static inline uint8_t pfpa_frame_len(const pfpa_decoder_t *d) { return pfpa_frame(d)[3]; }
static inline uint16_t pfpa_frame_seq(const pfpa_decoder_t *d) {
    return (uint16_t)(pfpa_frame(d)[4] | ((uint16_t)pfpa_frame(d)[5] << 8));
}
static inline const uint8_t *pfpa_frame_payload(const pfpa_decoder_t *d) { return pfpa_frame(d) + PFPA_HEADER_LEN; }

/* After handling a frame: drop it and look for another complete one already buffered. */
uint8_t pfpa_decoder_next(pfpa_decoder_t *d);
/* pfpa_decoder_next when the frame is all that is buffered (the common case): no call. */
static inline uint8_t pfpa_decoder_next_inline(pfpa_decoder_t *d) {
    if (d->ready && d->n == d->frame_len) {
        d->ready = 0;
        d->n = 0;
        d->start = 0;
        d->need = 0;
        d->drops++;
        return 0;
    }
    return pfpa_decoder_next(d);
}
/* The line went quiet with a partial frame buffered (e.g. its length byte was corrupted
 * and it claims more bytes than will come): abandon that candidate and rescan the rest.
 * Returns 1 if that exposes a complete frame (then call pfpa_decoder_next for more). */
uint8_t pfpa_decoder_flush(pfpa_decoder_t *d);
/* Bytes were lost before the decoder: drop the candidate (counted as discarded). */
void pfpa_decoder_abandon(pfpa_decoder_t *d);
/* Host-test helper: flush and write every frame recovered, as pfpa_decoder_feed_buf. */
uint32_t pfpa_decoder_flush_buf(pfpa_decoder_t *d, uint8_t *out, uint32_t out_cap, uint32_t *n_frames);

/* Host-test helper: feed n bytes, write each completed frame to out as
 * [type, len, seq_lo, seq_hi, payload...]; returns bytes written (stops before overflow). */
uint32_t pfpa_decoder_feed_buf(pfpa_decoder_t *d, const uint8_t *data, uint32_t n,
                               uint8_t *out, uint32_t out_cap, uint32_t *n_frames);
uint16_t pfpa_decoder_size(void);
/* Host-test helper: out = {discarded, length_errors, crc_errors}. */
void pfpa_decoder_counters(const pfpa_decoder_t *d, uint32_t out[3]);

#ifdef __cplusplus
}
#endif
#endif
