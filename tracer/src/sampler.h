// Where a pixel's samples fall: each pixel's own SplitMix64 generator, read by counter for a whole packet of
// lanes at once (pixels.h places the samples in their strata), and the sampler's planted faults (scene.h).
#pragma once
#include <cstdint>

#include "packet.h"
#include "scene.h"
#include "simd.h"

namespace wt {
namespace {

constexpr uint64_t kGamma = 0x9E3779B97F4A7C15ULL;  // SplitMix64's increment

inline uint64_t mix64(uint64_t x) {  // splitmix64 finaliser
    x += kGamma;
    x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ULL;
    x = (x ^ (x >> 27)) * 0x94D049BB133111EBULL;
    return x ^ (x >> 31);
}

// Jitter: each pixel has its own SplitMix64 generator (Steele, Lea and Flood) seeded with the pixel's key,
// so samples do not depend on scheduling; sample i uses its outputs 2i and 2i + 1, as uniform doubles in
// [0, 1). Output n is the finaliser of the state key + (n + 1) * gamma, so it can be read by counter, and
// the lanes of a packet are independent. For every lane, from its state z: u = output at z, v = the next.
inline void uniforms(const uint64_t* z, double* u, double* v) {
#if WT_AVX512
    const __m512i gamma = _mm512_set1_epi64(static_cast<long long>(kGamma));
    const __m512i m1 = _mm512_set1_epi64(static_cast<long long>(0xBF58476D1CE4E5B9ULL));
    const __m512i m2 = _mm512_set1_epi64(static_cast<long long>(0x94D049BB133111EBULL));
    const __m512d scale = _mm512_set1_pd(0x1.0p-53);
    auto mix = [&](__m512i x) {
        x = _mm512_mullo_epi64(_mm512_xor_si512(x, _mm512_srli_epi64(x, 30)), m1);
        x = _mm512_mullo_epi64(_mm512_xor_si512(x, _mm512_srli_epi64(x, 27)), m2);
        x = _mm512_xor_si512(x, _mm512_srli_epi64(x, 31));
        return _mm512_mul_pd(_mm512_cvtepu64_pd(_mm512_srli_epi64(x, 11)), scale);
    };
    for (int l = 0; l < kLanes; l += 8) {
        const __m512i zu = _mm512_load_si512(z + l);
        _mm512_store_pd(u + l, mix(zu));
        _mm512_store_pd(v + l, mix(_mm512_add_epi64(zu, gamma)));
    }
#else
    auto mix = [](uint64_t x) {
        x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ULL;
        x = (x ^ (x >> 27)) * 0x94D049BB133111EBULL;
        x ^= x >> 31;
        return static_cast<double>(x >> 11) * 0x1.0p-53;
    };
    for (int l = 0; l < kLanes; ++l) {
        u[l] = mix(z[l]);
        v[l] = mix(z[l] + kGamma);
    }
#endif
}

inline void plant_sampler_faults(uint32_t faults, double* u, double* v) {
    for (int l = 0; l < kLanes; ++l) {
        if (faults & kCorrelatedJitter) v[l] = u[l];
        if (faults & kHalfStratum) u[l] *= 0.5;
    }
}

}  // namespace
}  // namespace wt
