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

#ifdef __AVR__
#include <util/crc16.h>
/* avr-libc's poly 0x1021 MSB-first update (branch-free asm); with init 0xFFFF this is
 * CRC-16/CCITT-FALSE. The simavr harness checks it with its own bitwise CRC. */
static inline uint16_t pfpa_crc16_update(uint16_t crc, uint8_t byte) { return _crc_xmodem_update(crc, byte); }
#else
uint16_t pfpa_crc16_update(uint16_t crc, uint8_t byte);
#endif
uint16_t pfpa_crc16(const uint8_t *data, uint16_t n);

/* Write a complete frame into out (PFPA_FRAME_MAX bytes); returns its length, 0 if the
 * payload is too long. */
uint16_t pfpa_frame_encode(uint8_t type, uint16_t seq, const uint8_t *payload, uint8_t len,
                           uint8_t *out);

typedef struct {
    uint8_t buf[PFPA_FRAME_MAX];
    uint16_t n;                 /* bytes buffered; buf[0..n) starts at a candidate sync */
    uint8_t ready;              /* 1: buf holds a complete, CRC-checked frame */
    uint16_t frame_len;
    uint32_t discarded, length_errors, crc_errors;
} pfpa_decoder_t;

void pfpa_decoder_init(pfpa_decoder_t *d);
/* Feed one byte. Returns 1 when a frame is complete: read it with the accessors below
 * before the next call. */
uint8_t pfpa_decoder_feed(pfpa_decoder_t *d, uint8_t byte);
static inline uint8_t pfpa_frame_type(const pfpa_decoder_t *d) { return d->buf[2]; }
static inline uint8_t pfpa_frame_len(const pfpa_decoder_t *d) { return d->buf[3]; }
static inline uint16_t pfpa_frame_seq(const pfpa_decoder_t *d) {
    return (uint16_t)(d->buf[4] | ((uint16_t)d->buf[5] << 8));
}
static inline const uint8_t *pfpa_frame_payload(const pfpa_decoder_t *d) { return d->buf + PFPA_HEADER_LEN; }

/* After handling a frame: drop it and look for another complete one already buffered. */
uint8_t pfpa_decoder_next(pfpa_decoder_t *d);
/* The line went quiet with a partial frame buffered (e.g. its length byte was corrupted
 * and it claims more bytes than will come): abandon that candidate and rescan the rest.
 * Returns 1 if that exposes a complete frame (then call pfpa_decoder_next for more). */
uint8_t pfpa_decoder_flush(pfpa_decoder_t *d);
/* Host-test helper: flush and write every frame recovered, as pfpa_decoder_feed_buf. */
uint32_t pfpa_decoder_flush_buf(pfpa_decoder_t *d, uint8_t *out, uint32_t out_cap, uint32_t *n_frames);

/* Host-test helper: feed n bytes, write each completed frame to out as
 * [type, len, seq_lo, seq_hi, payload...]; returns bytes written (stops before overflow). */
uint32_t pfpa_decoder_feed_buf(pfpa_decoder_t *d, const uint8_t *data, uint32_t n,
                               uint8_t *out, uint32_t out_cap, uint32_t *n_frames);
uint16_t pfpa_decoder_size(void);

#ifdef __cplusplus
}
#endif
#endif
