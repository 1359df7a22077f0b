/* fx_rng.h -- counter-based random numbers, bit-identical to src/flexobs/rng.py.
 *
 * A value is a pure function of (seed, stream, counter), so it needs no generator state in the
 * FMU (get/set FMU state and many instances stay trivial) and a seed means the same run in the
 * numpy reference, the C FMUs and the pythonfmu FMUs. Only 64-bit integer arithmetic and one
 * exact integer-to-double conversion: no platform can round differently.
 */
#ifndef FX_RNG_H
#define FX_RNG_H

#include <stdint.h>

#define FX_STREAM_ENCODER 1u
#define FX_STREAM_PHASE 2u
#define FX_STREAM_EXCITATION 3u
#define FX_STREAM_TORQUE 4u /* the plant's motor-torque (process) noise */
#define FX_STREAM_AXIS3 8u  /* the Excitation's axis-3 sweep waypoints (issue 18) */

static inline uint64_t fx__mix64(uint64_t z) {
    z = (z ^ (z >> 30)) * UINT64_C(0xBF58476D1CE4E5B9);
    z = (z ^ (z >> 27)) * UINT64_C(0x94D049BB133111EB);
    return z ^ (z >> 31);
}

/* two splitmix64 finaliser rounds over seed, stream and counter (all modulo 2^64) */
static inline uint64_t fx_rng_block(uint64_t seed, uint64_t stream, uint64_t counter) {
    const uint64_t golden = UINT64_C(0x9E3779B97F4A7C15);
    uint64_t key = fx__mix64(seed ^ (stream * golden));
    return fx__mix64(key + counter * golden);
}

/* u in [0, 1) with 53 random bits */
static inline double fx_rng_uniform(uint64_t seed, uint64_t stream, uint64_t counter) {
    return (double)(fx_rng_block(seed, stream, counter) >> 11) * 0x1p-53;
}

/* Irwin-Hall: 12 midpoint-centred 32-bit uniforms minus 6; mean 0, variance 1, |x| <= 6 */
static inline double fx_rng_normal(uint64_t seed, uint64_t stream, uint64_t counter) {
    int64_t total = 0;
    for (uint64_t j = 0; j < 6; j++) {
        uint64_t b = fx_rng_block(seed, stream, 6 * counter + j);
        total += 2 * (int64_t)(b >> 32) + 2 * (int64_t)(b & 0xFFFFFFFFu) + 2;
    }
    return (double)(total - INT64_C(12) * INT64_C(4294967296)) * 0x1p-33;
}

#endif
