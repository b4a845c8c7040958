/* pfpa_protocol.cpp -- CRC, frame encoder, streaming decoder (see pfpa_protocol.h). */
#include <string.h>
#include "pfpa_protocol.h"

uint16_t pfpa_crc16(const uint8_t *data, uint16_t n) {
    uint16_t crc = 0xFFFFu;
    while (n--) crc = pfpa_crc16_update(crc, *data++);
    return crc;
}

uint16_t pfpa_frame_encode(uint8_t type, uint16_t seq, const uint8_t *payload, uint8_t len,
                           uint8_t *out) {
    if (len > PFPA_MAX_PAYLOAD) return 0;
    out[0] = PFPA_SYNC0;
    out[1] = PFPA_SYNC1;
    out[2] = type;
    out[3] = len;
    out[4] = (uint8_t)seq;
    out[5] = (uint8_t)(seq >> 8);
    if (len) memcpy(out + PFPA_HEADER_LEN, payload, len);
    uint16_t crc = pfpa_crc16(out + 2, (uint16_t)(PFPA_HEADER_LEN - 2 + len));
    out[PFPA_HEADER_LEN + len] = (uint8_t)crc;
    out[PFPA_HEADER_LEN + len + 1] = (uint8_t)(crc >> 8);
    return (uint16_t)(PFPA_HEADER_LEN + len + PFPA_CRC_LEN);
}

void pfpa_decoder_init(pfpa_decoder_t *d) { memset(d, 0, sizeof *d); }
uint16_t pfpa_decoder_size(void) { return (uint16_t)sizeof(pfpa_decoder_t); }
void pfpa_decoder_counters(const pfpa_decoder_t *d, uint32_t out[3]) {
    out[0] = d->discarded;
    out[1] = d->length_errors;
    out[2] = d->crc_errors;
}

static void drop(pfpa_decoder_t *d, uint16_t k) {
    d->need = 0;
    d->drops++;
    d->n = (uint16_t)(d->n - k);
    d->start = d->n ? (uint16_t)(d->start + k) : 0;
}

/* Process the candidate as far as it goes; returns 1 if a frame is complete at its start. */
static uint8_t process(pfpa_decoder_t *d) {
    for (;;) {
        const uint8_t *b = d->buf + d->start;
        uint16_t k = 0;
        while (k < d->n && b[k] != PFPA_SYNC0) k++;
        if (k) { d->discarded += k; drop(d, k); b = d->buf + d->start; }
        if (d->n >= 2 && b[1] != PFPA_SYNC1) { d->discarded++; drop(d, 1); continue; }
        if (d->n < PFPA_HEADER_LEN) {
            /* the sync is in: nothing is decided before the header is (the next bytes
             * only wait, pfpa_decoder_push stores them without a call) */
            if (d->n >= 2) d->need = PFPA_HEADER_LEN;
            return 0;
        }
        uint8_t len = b[3];
        if (len > PFPA_MAX_PAYLOAD) { d->length_errors++; d->discarded++; drop(d, 1); continue; }
        uint16_t end = (uint16_t)(PFPA_HEADER_LEN + len + PFPA_CRC_LEN);
        if (d->n < end) { d->need = end; return 0; }
        uint16_t crc = pfpa_crc16(b + 2, (uint16_t)(PFPA_HEADER_LEN - 2 + len));
        if (crc == (uint16_t)(b[end - 2] | ((uint16_t)b[end - 1] << 8))) {
            d->frame_len = end;
            d->ready = 1;
            return 1;
        }
        d->crc_errors++;
        d->discarded++;
        drop(d, 1);
    }
}

uint8_t pfpa_decoder_feed(pfpa_decoder_t *d, uint8_t byte) {
    if (d->ready) {                 /* the caller has consumed the previous frame */
        d->ready = 0;
        drop(d, d->frame_len);
    }
    if (d->n >= PFPA_FRAME_MAX) {   /* cannot happen: a frame never exceeds the buffer */
        d->discarded++;
        drop(d, 1);
    }
    if (d->start + d->n == PFPA_DECODER_CAP) {   /* at the end of buf: back to its front */
        memmove(d->buf, d->buf + d->start, d->n);
        d->start = 0;
    }
    d->buf[d->start + d->n++] = byte;
    if (d->n < d->need) return 0;   /* the candidate's header is in: wait for the rest */
    return process(d);
}

uint8_t pfpa_decoder_next(pfpa_decoder_t *d) {
    if (d->ready) {
        d->ready = 0;
        drop(d, d->frame_len);
    }
    return process(d);
}

void pfpa_decoder_abandon(pfpa_decoder_t *d) {
    if (d->ready) {
        d->ready = 0;
        drop(d, d->frame_len);
    }
    d->discarded += d->n;
    d->n = 0;
    d->need = 0;
    d->start = 0;
}

uint8_t pfpa_decoder_flush(pfpa_decoder_t *d) {
    if (d->ready) {
        d->ready = 0;
        drop(d, d->frame_len);
    }
    while (d->n) {              /* abandon the stale candidate at buf[0], rescan the rest */
        d->discarded++;
        drop(d, 1);
        if (process(d)) return 1;
    }
    return 0;
}

/* Append the decoder's ready frame to out as type, len, seq (2), payload; 0 if it does
 * not fit (the host-side batch decoders below stop there). */
static uint8_t emit_frame(const pfpa_decoder_t *d, uint8_t *out, uint32_t *w, uint32_t out_cap) {
    uint8_t len = pfpa_frame_len(d);
    if (*w + 4u + len > out_cap) return 0;
    out[(*w)++] = pfpa_frame_type(d);
    out[(*w)++] = len;
    out[(*w)++] = pfpa_frame(d)[4];
    out[(*w)++] = pfpa_frame(d)[5];
    memcpy(out + *w, pfpa_frame_payload(d), len);
    *w += len;
    return 1;
}

uint32_t pfpa_decoder_flush_buf(pfpa_decoder_t *d, uint8_t *out, uint32_t out_cap, uint32_t *n_frames) {
    uint32_t w = 0;
    *n_frames = 0;
    uint8_t got = pfpa_decoder_flush(d);
    while (got) {
        if (!emit_frame(d, out, &w, out_cap)) return w;
        (*n_frames)++;
        got = pfpa_decoder_next(d);
        if (!got) got = pfpa_decoder_flush(d);
    }
    return w;
}

uint32_t pfpa_decoder_feed_buf(pfpa_decoder_t *d, const uint8_t *data, uint32_t n,
                               uint8_t *out, uint32_t out_cap, uint32_t *n_frames) {
    uint32_t w = 0;
    *n_frames = 0;
    for (uint32_t i = 0; i < n; i++) {
        /* every frame the byte completes, as the firmware's loop takes them */
        for (uint8_t got = pfpa_decoder_feed(d, data[i]); got; got = pfpa_decoder_next(d)) {
            if (!emit_frame(d, out, &w, out_cap)) return w;
            (*n_frames)++;
        }
    }
    return w;
}
