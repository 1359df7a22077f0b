/*
 * flexobs FMU framework -- packed tables: a String parameter that carries double arrays of the
 * model (description.toml `packs`), so that FMI 2 importers see one variable, not one per table
 * entry (issue 27).  The encoding is flexobs/packed.py's: "" for all values +0.0, otherwise
 * "fxp1:" + the CRC-32 (zlib's) of the values' bytes in 8 lowercase hex digits + ":" + their
 * base64 (RFC 4648, padded), the values in the order of `packs`, each IEEE 754 binary64
 * little-endian.  Checked before anything is taken: length, checksum, every value finite.
 */
#include "fmu_internal.h"

#include <string.h>

#include <math.h> /* isfinite (a macro, no libm call) */

#define PACK_PREFIX "fxp1:"
#define PACK_PREFIX_LEN 5u
#define PACK_HEAD (PACK_PREFIX_LEN + 9u) /* prefix, 8 hex digits, ':' */

static const char B64[] = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";

static int b64_value(char c) {
    if (c >= 'A' && c <= 'Z') return c - 'A';
    if (c >= 'a' && c <= 'z') return c - 'a' + 26;
    if (c >= '0' && c <= '9') return c - '0' + 52;
    if (c == '+') return 62;
    if (c == '/') return 63;
    return -1;
}

static size_t pack_values(const FmuVariable *v) {
    size_t n = 0;
    uint32_t p;
    for (p = 0; p < v->npacks; p++) n += v->packs[p].count;
    return n;
}

size_t fmu_pack_chars(const FmuVariable *v) {
    return PACK_HEAD + 4 * ((8 * pack_values(v) + 2) / 3) + 1;
}

/* byte i of the values' little-endian encoding, read from m (no alignment, no host order) */
static uint8_t value_byte(const FmuVariable *v, const ModelData *m, size_t i) {
    size_t k = i / 8, p = 0;
    uint64_t bits;
    double x;
    while (k >= v->packs[p].count) k -= v->packs[p++].count;
    memcpy(&x, (const char *)m + v->packs[p].offset + k * sizeof x, sizeof x);
    memcpy(&bits, &x, sizeof bits);
    return (uint8_t)(bits >> (8 * (i % 8)));
}

static uint32_t crc32_update(uint32_t crc, uint8_t byte) {
    int b;
    crc ^= byte;
    for (b = 0; b < 8; b++) crc = (crc >> 1) ^ (0xEDB88320u & (0u - (crc & 1u)));
    return crc;
}

/* Decodes the base64 body of s into its bytes, one at a time: emit(i, byte, ctx). */
typedef void (*ByteSink)(size_t i, uint8_t byte, void *ctx);

static void b64_bytes(const char *body, size_t nbytes, ByteSink emit, void *ctx) {
    size_t i = 0, q;
    for (q = 0; i < nbytes; q += 4) {
        const uint32_t w = (uint32_t)b64_value(body[q]) << 18 |
                           (uint32_t)b64_value(body[q + 1]) << 12 |
                           (uint32_t)(body[q + 2] == '=' ? 0 : b64_value(body[q + 2])) << 6 |
                           (uint32_t)(body[q + 3] == '=' ? 0 : b64_value(body[q + 3]));
        int j;
        for (j = 2; j >= 0 && i < nbytes; j--) emit(i++, (uint8_t)(w >> (8 * j)), ctx);
    }
}

typedef struct {
    uint32_t crc;
    uint64_t bits; /* the value being assembled */
    int finite;
} CheckCtx;

static void check_byte(size_t i, uint8_t byte, void *ctx) {
    CheckCtx *c = (CheckCtx *)ctx;
    c->crc = crc32_update(c->crc, byte);
    c->bits |= (uint64_t)byte << (8 * (i % 8));
    if (i % 8 == 7) {
        double x;
        memcpy(&x, &c->bits, sizeof x);
        if (!isfinite(x)) c->finite = 0;
        c->bits = 0;
    }
}

const char *fmu_pack_check(FmuInstance *I, const FmuVariable *v, const char *s) {
    const size_t nbytes = 8 * pack_values(v);
    const size_t nchars = 4 * ((nbytes + 2) / 3);
    const size_t pad = (3 - nbytes % 3) % 3;
    CheckCtx c;
    size_t len, q;
    unsigned long crc = 0;
    if (!s) return fmu_msgf(&I->msg, "'%s': the value is NULL", v->name);
    if (s[0] == '\0') return NULL; /* all zero */
    len = strlen(s);
    if (len < PACK_HEAD || strncmp(s, PACK_PREFIX, PACK_PREFIX_LEN) != 0 ||
        s[PACK_HEAD - 1] != ':')
        return fmu_msgf(&I->msg, "'%s': not a packed table (expected '%s<crc32>:<base64>')",
                        v->name, PACK_PREFIX);
    for (q = PACK_PREFIX_LEN; q < PACK_HEAD - 1; q++) {
        const char h = s[q];
        const int d = h >= '0' && h <= '9' ? h - '0' : h >= 'a' && h <= 'f' ? h - 'a' + 10 : -1;
        if (d < 0) return fmu_msgf(&I->msg, "'%s': the checksum is not 8 hex digits", v->name);
        crc = crc << 4 | (unsigned long)d;
    }
    if (len - PACK_HEAD != nchars)
        return fmu_msgf(&I->msg, "'%s': the packed table has %zu base64 characters, the FMU's "
                                 "%zu values need %zu", v->name, len - PACK_HEAD,
                        pack_values(v), nchars);
    for (q = 0; q < nchars; q++) {
        const char ch = s[PACK_HEAD + q];
        if (b64_value(ch) < 0 && !(ch == '=' && q >= nchars - pad))
            return fmu_msgf(&I->msg, "'%s': the packed table is not valid base64", v->name);
    }
    c.crc = 0xFFFFFFFFu;
    c.bits = 0;
    c.finite = 1;
    b64_bytes(s + PACK_HEAD, nbytes, check_byte, &c);
    if ((c.crc ^ 0xFFFFFFFFu) != (uint32_t)crc)
        return fmu_msgf(&I->msg, "'%s': the packed table's checksum does not match its values",
                        v->name);
    if (!c.finite)
        return fmu_msgf(&I->msg, "'%s': the packed table holds a value that is not finite",
                        v->name);
    return NULL;
}

typedef struct {
    const FmuVariable *v;
    ModelData *m;
    uint64_t bits;
} DecodeCtx;

static void store_byte(size_t i, uint8_t byte, void *ctx) {
    DecodeCtx *c = (DecodeCtx *)ctx;
    c->bits |= (uint64_t)byte << (8 * (i % 8));
    if (i % 8 == 7) {
        size_t k = i / 8, p = 0;
        double x;
        while (k >= c->v->packs[p].count) k -= c->v->packs[p++].count;
        memcpy(&x, &c->bits, sizeof x);
        memcpy((char *)c->m + c->v->packs[p].offset + k * sizeof x, &x, sizeof x);
        c->bits = 0;
    }
}

void fmu_pack_decode(const FmuVariable *v, const char *s, ModelData *m) {
    uint32_t p;
    if (s[0] == '\0') {
        for (p = 0; p < v->npacks; p++)
            memset((char *)m + v->packs[p].offset, 0, v->packs[p].count * sizeof(double));
        return;
    }
    {
        DecodeCtx c;
        c.v = v;
        c.m = m;
        c.bits = 0;
        b64_bytes(s + PACK_HEAD, 8 * pack_values(v), store_byte, &c);
    }
}

void fmu_pack_encode(const FmuVariable *v, const ModelData *m, char *out) {
    static const char HEX[] = "0123456789abcdef";
    const size_t nbytes = 8 * pack_values(v);
    uint32_t crc = 0xFFFFFFFFu;
    size_t i, o = PACK_HEAD;
    int zero = 1, d;
    for (i = 0; i < nbytes; i++) {
        const uint8_t b = value_byte(v, m, i);
        crc = crc32_update(crc, b);
        if (b) zero = 0;
    }
    if (zero) { /* the canonical form of all +0.0 */
        out[0] = '\0';
        return;
    }
    crc ^= 0xFFFFFFFFu;
    memcpy(out, PACK_PREFIX, PACK_PREFIX_LEN);
    for (d = 0; d < 8; d++) out[PACK_PREFIX_LEN + d] = HEX[(crc >> (28 - 4 * d)) & 0xFu];
    out[PACK_HEAD - 1] = ':';
    for (i = 0; i < nbytes; i += 3) {
        const uint32_t w = (uint32_t)value_byte(v, m, i) << 16 |
                           (i + 1 < nbytes ? (uint32_t)value_byte(v, m, i + 1) << 8 : 0u) |
                           (i + 2 < nbytes ? (uint32_t)value_byte(v, m, i + 2) : 0u);
        out[o++] = B64[(w >> 18) & 63u];
        out[o++] = B64[(w >> 12) & 63u];
        out[o++] = i + 1 < nbytes ? B64[(w >> 6) & 63u] : '=';
        out[o++] = i + 2 < nbytes ? B64[w & 63u] : '=';
    }
    out[o] = '\0';
}
