// A packet's lanes as one value of kWidth doubles, and masks of kWidth lanes. With AVX-512 a value is a
// pair of registers; with AVX2 and FMA (most x86-64 chips without AVX-512) four; otherwise a plain array
// whose loops the compiler vectorises as far as it can. The AVX2 value does each operation as the plain
// array does (the same IEEE operations, the same order in reduce_add, 1 / sqrt for rsqrt), so on a chip
// without AVX-512 the images are those of the plain arrays, bit for bit.
// Written out because GCC's auto-vectoriser gave up on the shading loops (a loop-invariant branch or a
// gather was enough), leaving them scalar.
#pragma once
#include <cmath>
#include <cstdint>

// The vector code needs AVX-512 F and DQ (every AVX-512 chip since Skylake-SP; not Knights Landing).
#if defined(__AVX512F__) && defined(__AVX512DQ__)
#define WT_AVX512 1
#define WT_AVX2 0
#include <immintrin.h>
#elif defined(__AVX2__) && defined(__FMA__)
#define WT_AVX512 0
#define WT_AVX2 1
#include <immintrin.h>
#else
#define WT_AVX512 0
#define WT_AVX2 0
#endif

namespace wt {

using Mask = unsigned;  // bit k is lane k

// Every helper here is a few instructions on values of several registers: always inlined, because GCC's
// inliner, left to itself, outlined cross() once the traversal had a second caller, and returning six
// registers through memory made the whole render 25-40 % slower.
#define WT_INLINE inline __attribute__((always_inline))

// Lanes per value: two AVX-512 registers. A packet's traversal is one long chain of dependent loads and
// compares, latency-bound at 8 lanes; the second register fills that latency with useful work (measured:
// 16 lanes traced about 1.3x faster than 8 on coherent scenes).
constexpr int kWidth = 16;

// a * b + c rounded once where the chip fuses (FMA), else twice as the plain arrays are: spelt out where a
// result must not depend on whether GCC fuses a product and a sum by itself (the film's sums of squares).
WT_INLINE double fmadd(double a, double b, double c) {
#ifdef __FMA__
    return std::fma(a, b, c);
#else
    return a * b + c;
#endif
}

#if WT_AVX512

template <int W>
struct VN {
    using V = VN;
    static constexpr int N = W / 8;
    __m512d v[N];
    VN() = default;
    VN(double x) { for (int i = 0; i < N; ++i) v[i] = _mm512_set1_pd(x); }
    static V load(const double* p) { V r; for (int i = 0; i < N; ++i) r.v[i] = _mm512_load_pd(p + 8 * i); return r; }
    static V loadu(const double* p) { V r; for (int i = 0; i < N; ++i) r.v[i] = _mm512_loadu_pd(p + 8 * i); return r; }
    void store(double* p) const { for (int i = 0; i < N; ++i) _mm512_store_pd(p + 8 * i, v[i]); }
#define WT_BIN(op, fn) \
    friend V operator op(const V& a, const V& b) { V r; for (int i = 0; i < N; ++i) r.v[i] = fn(a.v[i], b.v[i]); return r; }
    WT_BIN(+, _mm512_add_pd) WT_BIN(-, _mm512_sub_pd) WT_BIN(*, _mm512_mul_pd) WT_BIN(/, _mm512_div_pd)
#undef WT_BIN
    friend V operator-(const V& a) {
        V r;
        for (int i = 0; i < N; ++i) r.v[i] = _mm512_xor_pd(a.v[i], _mm512_set1_pd(-0.0));
        return r;
    }
#define WT_CMP(op, pred) \
    friend Mask operator op(const V& a, const V& b) { \
        Mask m = 0; \
        for (int i = 0; i < N; ++i) m |= static_cast<Mask>(_mm512_cmp_pd_mask(a.v[i], b.v[i], pred)) << (8 * i); \
        return m; \
    }
    WT_CMP(<, _CMP_LT_OQ) WT_CMP(<=, _CMP_LE_OQ) WT_CMP(>, _CMP_GT_OQ) WT_CMP(>=, _CMP_GE_OQ)
    WT_CMP(!=, _CMP_NEQ_UQ)
#undef WT_CMP
};
#define WT_UN(name, expr) \
    template <int W> WT_INLINE VN<W> name(const VN<W>& a) { \
        VN<W> r; \
        for (int i = 0; i < VN<W>::N; ++i) { const __m512d x = a.v[i]; r.v[i] = expr; } \
        return r; \
    }
WT_UN(sqrt, _mm512_sqrt_pd(x))
WT_UN(floor, _mm512_roundscale_pd(x, _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC))  // std::floor's result
// 1 / sqrt(x) within about 2 ulp, for x > 0: the 14-bit estimate and two Newton steps (14, 28, 56 bits),
// in place of a square root and a division, which took about half the time spent making camera and
// shadow rays (profiled on the knot).
template <int W> WT_INLINE VN<W> rsqrt(const VN<W>& a) {
    VN<W> r;
    for (int i = 0; i < VN<W>::N; ++i) {
        const __m512d x = a.v[i], y0 = _mm512_rsqrt14_pd(x), h = _mm512_mul_pd(x, _mm512_set1_pd(0.5));
        const __m512d y1 = _mm512_mul_pd(y0, _mm512_fnmadd_pd(_mm512_mul_pd(h, y0), y0, _mm512_set1_pd(1.5)));
        r.v[i] = _mm512_mul_pd(y1, _mm512_fnmadd_pd(_mm512_mul_pd(h, y1), y1, _mm512_set1_pd(1.5)));
    }
    return r;
}
WT_UN(abs, _mm512_abs_pd(x))
#undef WT_UN
// min / max give the second operand on NaN, like the ternaries they replace (a < b ? a : b).
template <int W> WT_INLINE VN<W> min(const VN<W>& a, const VN<W>& b) {
    VN<W> r;
    for (int i = 0; i < VN<W>::N; ++i) r.v[i] = _mm512_min_pd(a.v[i], b.v[i]);
    return r;
}
template <int W> WT_INLINE VN<W> max(const VN<W>& a, const VN<W>& b) {
    VN<W> r;
    for (int i = 0; i < VN<W>::N; ++i) r.v[i] = _mm512_max_pd(a.v[i], b.v[i]);
    return r;
}
// a * b + c rounded once, where the result must not depend on GCC's choice to fuse (the film's sums).
template <int W> WT_INLINE VN<W> fmadd(const VN<W>& a, const VN<W>& b, const VN<W>& c) {
    VN<W> r;
    for (int i = 0; i < VN<W>::N; ++i) r.v[i] = _mm512_fmadd_pd(a.v[i], b.v[i], c.v[i]);
    return r;
}
template <int W> WT_INLINE VN<W> select(Mask m, const VN<W>& a, const VN<W>& b) {
    VN<W> r;
    for (int i = 0; i < VN<W>::N; ++i)
        r.v[i] = _mm512_mask_blend_pd(static_cast<__mmask8>(m >> (8 * i)), b.v[i], a.v[i]);
    return r;
}
template <int W> WT_INLINE double reduce_add(const VN<W>& a) {
    __m512d s = a.v[0];
    for (int i = 1; i < VN<W>::N; ++i) s = _mm512_add_pd(s, a.v[i]);
    return _mm512_reduce_add_pd(s);
}
template <int W> WT_INLINE Mask isfinite(const VN<W>& a) {  // |a| < inf, false for NaN
    Mask m = 0;
    for (int i = 0; i < VN<W>::N; ++i)
        m |= static_cast<Mask>(_mm512_cmp_pd_mask(_mm512_abs_pd(a.v[i]), _mm512_set1_pd(INFINITY), _CMP_LT_OQ)) << (8 * i);
    return m;
}

#elif WT_AVX2

// Lane k of a 4-lane (or 8-lane) register is all ones where bit k of m is set.
WT_INLINE __m256d lanes4(unsigned m) {
    const __m256i bit = _mm256_setr_epi64x(1, 2, 4, 8);
    return _mm256_castsi256_pd(_mm256_cmpeq_epi64(_mm256_and_si256(_mm256_set1_epi64x(m), bit), bit));
}
WT_INLINE __m256 lanes8(unsigned m) {
    const __m256i bit = _mm256_setr_epi32(1, 2, 4, 8, 16, 32, 64, 128);
    return _mm256_castsi256_ps(_mm256_cmpeq_epi32(_mm256_and_si256(_mm256_set1_epi32(static_cast<int>(m)), bit), bit));
}

template <int W>
struct VN {
    using V = VN;
    static constexpr int N = W / 4;
    __m256d v[N];
    VN() = default;
    VN(double x) { for (int i = 0; i < N; ++i) v[i] = _mm256_set1_pd(x); }
    static V load(const double* p) { V r; for (int i = 0; i < N; ++i) r.v[i] = _mm256_load_pd(p + 4 * i); return r; }
    static V loadu(const double* p) { V r; for (int i = 0; i < N; ++i) r.v[i] = _mm256_loadu_pd(p + 4 * i); return r; }
    void store(double* p) const { for (int i = 0; i < N; ++i) _mm256_store_pd(p + 4 * i, v[i]); }
#define WT_BIN(op, fn) \
    friend V operator op(const V& a, const V& b) { V r; for (int i = 0; i < N; ++i) r.v[i] = fn(a.v[i], b.v[i]); return r; }
    WT_BIN(+, _mm256_add_pd) WT_BIN(-, _mm256_sub_pd) WT_BIN(*, _mm256_mul_pd) WT_BIN(/, _mm256_div_pd)
#undef WT_BIN
    friend V operator-(const V& a) {
        V r;
        for (int i = 0; i < N; ++i) r.v[i] = _mm256_xor_pd(a.v[i], _mm256_set1_pd(-0.0));
        return r;
    }
#define WT_CMP(op, pred) \
    friend Mask operator op(const V& a, const V& b) { \
        Mask m = 0; \
        for (int i = 0; i < N; ++i) m |= static_cast<Mask>(_mm256_movemask_pd(_mm256_cmp_pd(a.v[i], b.v[i], pred))) << (4 * i); \
        return m; \
    }
    WT_CMP(<, _CMP_LT_OQ) WT_CMP(<=, _CMP_LE_OQ) WT_CMP(>, _CMP_GT_OQ) WT_CMP(>=, _CMP_GE_OQ)
    WT_CMP(!=, _CMP_NEQ_UQ)
#undef WT_CMP
};
#define WT_UN(name, expr) \
    template <int W> WT_INLINE VN<W> name(const VN<W>& a) { \
        VN<W> r; \
        for (int i = 0; i < VN<W>::N; ++i) { const __m256d x = a.v[i]; r.v[i] = expr; } \
        return r; \
    }
WT_UN(sqrt, _mm256_sqrt_pd(x))
WT_UN(floor, _mm256_round_pd(x, _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC))
WT_UN(rsqrt, _mm256_div_pd(_mm256_set1_pd(1.0), _mm256_sqrt_pd(x)))  // as the plain arrays: 1 / sqrt(x)
WT_UN(abs, _mm256_andnot_pd(_mm256_set1_pd(-0.0), x))
#undef WT_UN
// minpd / maxpd are a < b ? a : b and a > b ? a : b, the second operand on NaN, as the plain arrays.
template <int W> WT_INLINE VN<W> min(const VN<W>& a, const VN<W>& b) {
    VN<W> r;
    for (int i = 0; i < VN<W>::N; ++i) r.v[i] = _mm256_min_pd(a.v[i], b.v[i]);
    return r;
}
template <int W> WT_INLINE VN<W> max(const VN<W>& a, const VN<W>& b) {
    VN<W> r;
    for (int i = 0; i < VN<W>::N; ++i) r.v[i] = _mm256_max_pd(a.v[i], b.v[i]);
    return r;
}
template <int W> WT_INLINE VN<W> fmadd(const VN<W>& a, const VN<W>& b, const VN<W>& c) {
    VN<W> r;
    for (int i = 0; i < VN<W>::N; ++i) r.v[i] = _mm256_fmadd_pd(a.v[i], b.v[i], c.v[i]);
    return r;
}
template <int W> WT_INLINE VN<W> select(Mask m, const VN<W>& a, const VN<W>& b) {
    VN<W> r;
    for (int i = 0; i < VN<W>::N; ++i) r.v[i] = _mm256_blendv_pd(b.v[i], a.v[i], lanes4(m >> (4 * i)));
    return r;
}
template <int W> WT_INLINE double reduce_add(const VN<W>& a) {  // lane by lane, in order, as the plain arrays
    alignas(32) double l[W];
    a.store(l);
    double s = 0;
    for (int k = 0; k < W; ++k) s += l[k];
    return s;
}
template <int W> WT_INLINE Mask isfinite(const VN<W>& a) {  // |a| < inf, false for NaN
    Mask m = 0;
    for (int i = 0; i < VN<W>::N; ++i)
        m |= static_cast<Mask>(_mm256_movemask_pd(_mm256_cmp_pd(_mm256_andnot_pd(_mm256_set1_pd(-0.0), a.v[i]),
                                                                _mm256_set1_pd(INFINITY), _CMP_LT_OQ))) << (4 * i);
    return m;
}

#else

template <int W>
struct VN {
    using V = VN;
    double v[W];
    VN() = default;
    VN(double x) { for (int k = 0; k < W; ++k) v[k] = x; }
    static V load(const double* p) { V r; for (int k = 0; k < W; ++k) r.v[k] = p[k]; return r; }
    static V loadu(const double* p) { return load(p); }
    void store(double* p) const { for (int k = 0; k < W; ++k) p[k] = v[k]; }
#define WT_BIN(op) \
    friend V operator op(const V& a, const V& b) { V r; for (int k = 0; k < W; ++k) r.v[k] = a.v[k] op b.v[k]; return r; }
    WT_BIN(+) WT_BIN(-) WT_BIN(*) WT_BIN(/)
#undef WT_BIN
    friend V operator-(const V& a) { V r; for (int k = 0; k < W; ++k) r.v[k] = -a.v[k]; return r; }
#define WT_CMP(op) \
    friend Mask operator op(const V& a, const V& b) { \
        Mask m = 0; \
        for (int k = 0; k < W; ++k) m |= Mask(a.v[k] op b.v[k]) << k; \
        return m; \
    }
    WT_CMP(<) WT_CMP(<=) WT_CMP(>) WT_CMP(>=) WT_CMP(!=)
#undef WT_CMP
};
template <int W> WT_INLINE VN<W> sqrt(const VN<W>& a) { VN<W> r; for (int k = 0; k < W; ++k) r.v[k] = std::sqrt(a.v[k]); return r; }
template <int W> WT_INLINE VN<W> abs(const VN<W>& a) { VN<W> r; for (int k = 0; k < W; ++k) r.v[k] = std::fabs(a.v[k]); return r; }
template <int W> WT_INLINE VN<W> floor(const VN<W>& a) { VN<W> r; for (int k = 0; k < W; ++k) r.v[k] = std::floor(a.v[k]); return r; }
template <int W> WT_INLINE VN<W> rsqrt(const VN<W>& a) { VN<W> r; for (int k = 0; k < W; ++k) r.v[k] = 1.0 / std::sqrt(a.v[k]); return r; }
template <int W> WT_INLINE VN<W> min(const VN<W>& a, const VN<W>& b) { VN<W> r; for (int k = 0; k < W; ++k) r.v[k] = a.v[k] < b.v[k] ? a.v[k] : b.v[k]; return r; }
template <int W> WT_INLINE VN<W> max(const VN<W>& a, const VN<W>& b) { VN<W> r; for (int k = 0; k < W; ++k) r.v[k] = a.v[k] > b.v[k] ? a.v[k] : b.v[k]; return r; }
template <int W> WT_INLINE VN<W> fmadd(const VN<W>& a, const VN<W>& b, const VN<W>& c) {
    VN<W> r;
    for (int k = 0; k < W; ++k) r.v[k] = fmadd(a.v[k], b.v[k], c.v[k]);
    return r;
}
template <int W> WT_INLINE VN<W> select(Mask m, const VN<W>& a, const VN<W>& b) {
    VN<W> r;
    for (int k = 0; k < W; ++k) r.v[k] = (m >> k) & 1u ? a.v[k] : b.v[k];
    return r;
}
template <int W> WT_INLINE double reduce_add(const VN<W>& a) {
    double s = 0;
    for (int k = 0; k < W; ++k) s += a.v[k];
    return s;
}
template <int W> WT_INLINE Mask isfinite(const VN<W>& a) {
    Mask m = 0;
    for (int k = 0; k < W; ++k) m |= Mask(std::isfinite(a.v[k])) << k;
    return m;
}

#endif

using V = VN<kWidth>;

// Single-precision lanes for the BVH's box tests (boxes are stored as floats): a packet's 16 lanes in one
// AVX-512 register.
template <int W> struct VF;

#if WT_AVX512
static_assert(kWidth == 16, "the float box test holds a packet in one AVX-512 register");
template <> struct VF<16> {
    __m512 v;
    VF() = default;
    VF(__m512 x) : v(x) {}
    VF(float x) : v(_mm512_set1_ps(x)) {}
    static VF load(const float* p) { return _mm512_load_ps(p); }
    friend VF operator*(VF a, VF b) { return _mm512_mul_ps(a.v, b.v); }
    friend VF operator+(VF a, VF b) { return _mm512_add_ps(a.v, b.v); }
    friend Mask operator<=(VF a, VF b) { return _mm512_cmp_ps_mask(a.v, b.v, _CMP_LE_OQ); }
    friend VF min(VF a, VF b) { return _mm512_min_ps(a.v, b.v); }
    friend VF max(VF a, VF b) { return _mm512_max_ps(a.v, b.v); }
    friend VF fmsub(VF a, VF b, VF c) { return _mm512_fmsub_ps(a.v, b.v, c.v); }
    friend VF fmadd(VF a, VF b, VF c) { return _mm512_fmadd_ps(a.v, b.v, c.v); }
    friend VF operator/(VF a, VF b) { return _mm512_div_ps(a.v, b.v); }
    friend Mask operator<(VF a, VF b) { return _mm512_cmp_ps_mask(a.v, b.v, _CMP_LT_OQ); }
    friend Mask not_greater(VF a, VF b) { return _mm512_cmp_ps_mask(a.v, b.v, _CMP_NGT_UQ); }  // true for NaN
    friend VF abs(VF a) { return _mm512_andnot_ps(_mm512_set1_ps(-0.0f), a.v); }
    friend VF select(Mask m, VF a, VF b) { return _mm512_mask_blend_ps(static_cast<__mmask16>(m), b.v, a.v); }
};
// Double to float lanes, rounded to nearest or upwards (the smallest float >= x), and back (exact).
template <int R>
WT_INLINE __m256 cvt8(__m512d x) { return _mm512_cvt_roundpd_ps(x, R | _MM_FROUND_NO_EXC); }
template <int R, int W> WT_INLINE VF<W> to_float(const VN<W>& x);
template <> WT_INLINE VF<16> to_float<_MM_FROUND_TO_NEAREST_INT, 16>(const VN<16>& x) {
    return _mm512_insertf32x8(_mm512_castps256_ps512(cvt8<_MM_FROUND_TO_NEAREST_INT>(x.v[0])),
                              cvt8<_MM_FROUND_TO_NEAREST_INT>(x.v[1]), 1);
}
template <> WT_INLINE VF<16> to_float<_MM_FROUND_TO_POS_INF, 16>(const VN<16>& x) {
    return _mm512_insertf32x8(_mm512_castps256_ps512(cvt8<_MM_FROUND_TO_POS_INF>(x.v[0])),
                              cvt8<_MM_FROUND_TO_POS_INF>(x.v[1]), 1);
}
template <int W> WT_INLINE VF<W> float_nearest(const VN<W>& x) { return to_float<_MM_FROUND_TO_NEAREST_INT, W>(x); }
template <int W> WT_INLINE VF<W> float_up(const VN<W>& x) { return to_float<_MM_FROUND_TO_POS_INF, W>(x); }
WT_INLINE VN<16> to_double(const VF<16>& x) {
    VN<16> r;
    r.v[0] = _mm512_cvtps_pd(_mm512_castps512_ps256(x.v));
    r.v[1] = _mm512_cvtps_pd(_mm512_extractf32x8_ps(x.v, 1));
    return r;
}
#elif WT_AVX2
static_assert(kWidth == 16, "the float box test holds a packet in two AVX registers");
template <> struct VF<16> {
    __m256 v[2];
    VF() = default;
    VF(float x) { v[0] = v[1] = _mm256_set1_ps(x); }
    static VF load(const float* p) { VF r; r.v[0] = _mm256_load_ps(p); r.v[1] = _mm256_load_ps(p + 8); return r; }
#define WT_F(name, fn) \
    friend VF name(VF a, VF b) { VF r; r.v[0] = fn(a.v[0], b.v[0]); r.v[1] = fn(a.v[1], b.v[1]); return r; }
    WT_F(operator*, _mm256_mul_ps)
    WT_F(operator+, _mm256_add_ps)
    WT_F(operator/, _mm256_div_ps)
    WT_F(min, _mm256_min_ps)
    WT_F(max, _mm256_max_ps)
#undef WT_F
#define WT_FC(name, pred) \
    friend Mask name(VF a, VF b) { \
        return static_cast<Mask>(_mm256_movemask_ps(_mm256_cmp_ps(a.v[0], b.v[0], pred))) | \
               static_cast<Mask>(_mm256_movemask_ps(_mm256_cmp_ps(a.v[1], b.v[1], pred))) << 8; \
    }
    WT_FC(operator<=, _CMP_LE_OQ)
    WT_FC(operator<, _CMP_LT_OQ)
    WT_FC(not_greater, _CMP_NGT_UQ)  // true for NaN
#undef WT_FC
    friend VF fmsub(VF a, VF b, VF c) { VF r; for (int i = 0; i < 2; ++i) r.v[i] = _mm256_fmsub_ps(a.v[i], b.v[i], c.v[i]); return r; }
    friend VF fmadd(VF a, VF b, VF c) { VF r; for (int i = 0; i < 2; ++i) r.v[i] = _mm256_fmadd_ps(a.v[i], b.v[i], c.v[i]); return r; }
    friend VF abs(VF a) { VF r; for (int i = 0; i < 2; ++i) r.v[i] = _mm256_andnot_ps(_mm256_set1_ps(-0.0f), a.v[i]); return r; }
    friend VF select(Mask m, VF a, VF b) {
        VF r;
        for (int i = 0; i < 2; ++i) r.v[i] = _mm256_blendv_ps(b.v[i], a.v[i], lanes8(m >> (8 * i)));
        return r;
    }
};
// Double to float lanes, rounded to nearest (the default rounding), or upwards: nearest, then one float up
// where that fell below x (the plain arrays' nextafter, on the float's bits: +1 above zero, -1 below it, the
// smallest subnormal from a zero). And back, exact.
WT_INLINE __m256 join(__m128 lo, __m128 hi) { return _mm256_insertf128_ps(_mm256_castps128_ps256(lo), hi, 1); }
template <int W> WT_INLINE VF<W> float_nearest(const VN<W>& x) {
    VF<W> r;
    for (int i = 0; i < 2; ++i) r.v[i] = join(_mm256_cvtpd_ps(x.v[2 * i]), _mm256_cvtpd_ps(x.v[2 * i + 1]));
    return r;
}
WT_INLINE __m128 up4(__m256d x) {
    const __m128 f = _mm256_cvtpd_ps(x);
    const int below = _mm256_movemask_pd(_mm256_cmp_pd(_mm256_cvtps_pd(f), x, _CMP_LT_OQ));
    if (!below) return f;
    const __m128i bit = _mm_setr_epi32(1, 2, 4, 8);
    const __m128i sel = _mm_cmpeq_epi32(_mm_and_si128(_mm_set1_epi32(below), bit), bit);
    const __m128i fi = _mm_castps_si128(f);
    const __m128i zero = _mm_castps_si128(_mm_cmpeq_ps(f, _mm_setzero_ps()));
    const __m128i step = _mm_or_si128(_mm_srai_epi32(fi, 31), _mm_set1_epi32(1));  // -1 below zero, +1 above
    const __m128i up = _mm_blendv_epi8(_mm_add_epi32(fi, step), _mm_set1_epi32(1), zero);
    return _mm_castsi128_ps(_mm_blendv_epi8(fi, up, sel));
}
template <int W> WT_INLINE VF<W> float_up(const VN<W>& x) {
    VF<W> r;
    for (int i = 0; i < 2; ++i) r.v[i] = join(up4(x.v[2 * i]), up4(x.v[2 * i + 1]));
    return r;
}
WT_INLINE VN<16> to_double(const VF<16>& x) {
    VN<16> r;
    for (int i = 0; i < 2; ++i) {
        r.v[2 * i] = _mm256_cvtps_pd(_mm256_castps256_ps128(x.v[i]));
        r.v[2 * i + 1] = _mm256_cvtps_pd(_mm256_extractf128_ps(x.v[i], 1));
    }
    return r;
}
#else
template <int W> struct VF {
    float v[W];
    VF() = default;
    VF(float x) { for (int k = 0; k < W; ++k) v[k] = x; }
    static VF load(const float* p) { VF r; for (int k = 0; k < W; ++k) r.v[k] = p[k]; return r; }
#define WT_F(name, expr) \
    friend VF name(VF a, VF b) { VF r; for (int k = 0; k < W; ++k) r.v[k] = expr; return r; }
    WT_F(operator*, a.v[k] * b.v[k])
    WT_F(operator+, a.v[k] + b.v[k])
    WT_F(min, a.v[k] < b.v[k] ? a.v[k] : b.v[k])
    WT_F(max, a.v[k] > b.v[k] ? a.v[k] : b.v[k])
#undef WT_F
    friend Mask operator<=(VF a, VF b) { Mask m = 0; for (int k = 0; k < W; ++k) m |= Mask(a.v[k] <= b.v[k]) << k; return m; }
    // Unfused without FMA hardware (std::fma would be a library call): one more rounding, of the product,
    // which the box test's margins cover (packet.cpp).
    friend VF fmsub(VF a, VF b, VF c) { VF r; for (int k = 0; k < W; ++k) r.v[k] = a.v[k] * b.v[k] - c.v[k]; return r; }
    friend VF fmadd(VF a, VF b, VF c) { VF r; for (int k = 0; k < W; ++k) r.v[k] = a.v[k] * b.v[k] + c.v[k]; return r; }
    friend VF operator/(VF a, VF b) { VF r; for (int k = 0; k < W; ++k) r.v[k] = a.v[k] / b.v[k]; return r; }
    friend Mask operator<(VF a, VF b) { Mask m = 0; for (int k = 0; k < W; ++k) m |= Mask(a.v[k] < b.v[k]) << k; return m; }
    friend Mask not_greater(VF a, VF b) { Mask m = 0; for (int k = 0; k < W; ++k) m |= Mask(!(a.v[k] > b.v[k])) << k; return m; }
    friend VF abs(VF a) { VF r; for (int k = 0; k < W; ++k) r.v[k] = std::fabs(a.v[k]); return r; }
    friend VF select(Mask m, VF a, VF b) { VF r; for (int k = 0; k < W; ++k) r.v[k] = (m >> k) & 1u ? a.v[k] : b.v[k]; return r; }
};
template <int W> WT_INLINE VF<W> float_nearest(const VN<W>& x) {
    VF<W> r;
    for (int k = 0; k < W; ++k) r.v[k] = static_cast<float>(x.v[k]);
    return r;
}
template <int W> WT_INLINE VF<W> float_up(const VN<W>& x) {
    VF<W> r;
    for (int k = 0; k < W; ++k) {
        const float f = static_cast<float>(x.v[k]);
        r.v[k] = static_cast<double>(f) < x.v[k] ? std::nextafter(f, INFINITY) : f;
    }
    return r;
}
template <int W> WT_INLINE VN<W> to_double(const VF<W>& x) {
    VN<W> r;
    for (int k = 0; k < W; ++k) r.v[k] = x.v[k];
    return r;
}
#endif

// Integer lanes (primitive ids): prim[k] = value for the lanes k in m, and the lanes k with v[k] == x.
WT_INLINE void store_where(Mask m, int32_t value, int32_t* v) {
#if WT_AVX512
    static_assert(kWidth == 16, "one masked store of 16 lanes");
    _mm512_mask_storeu_epi32(v, static_cast<__mmask16>(m), _mm512_set1_epi32(value));
#else
    for (; m; m &= m - 1) v[__builtin_ctz(m)] = value;
#endif
}
WT_INLINE Mask lanes_equal(const int32_t* v, int32_t x) {
#if WT_AVX512
    static_assert(kWidth == 16, "one compare of 16 lanes");
    return _mm512_cmpeq_epi32_mask(_mm512_loadu_si512(v), _mm512_set1_epi32(x));
#elif WT_AVX2
    static_assert(kWidth == 16, "two compares of 8 lanes");
    const __m256i xs = _mm256_set1_epi32(x);
    auto eq = [&](int i) {
        const __m256i a = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(v + 8 * i));
        return static_cast<Mask>(_mm256_movemask_ps(_mm256_castsi256_ps(_mm256_cmpeq_epi32(a, xs))));
    };
    return eq(0) | eq(1) << 8;
#else
    Mask m = 0;
    for (int k = 0; k < kWidth; ++k) m |= Mask(v[k] == x) << k;
    return m;
#endif
}

template <int W>
struct V3N {
    using V = VN<W>;
    using V3 = V3N;
    V x, y, z;
    V3N() = default;
    V3N(V a, V b, V c) : x(a), y(b), z(c) {}
    static V3 load(const double* a, const double* b, const double* c) { return {V::load(a), V::load(b), V::load(c)}; }
    static V3 splat(double a, double b, double c) { return {V(a), V(b), V(c)}; }
    void store(double* a, double* b, double* c) const { x.store(a); y.store(b); z.store(c); }
    friend V3 operator+(const V3& a, const V3& b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
    friend V3 operator-(const V3& a, const V3& b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
    friend V3 operator*(const V3& a, const V3& b) { return {a.x * b.x, a.y * b.y, a.z * b.z}; }
    friend V3 operator*(const V3& a, V s) { return {a.x * s, a.y * s, a.z * s}; }
};
template <int W> WT_INLINE VN<W> dot(const V3N<W>& a, const V3N<W>& b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
template <int W> WT_INLINE V3N<W> cross(const V3N<W>& a, const V3N<W>& b) {
    return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}
template <int W> WT_INLINE V3N<W> select(Mask m, const V3N<W>& a, const V3N<W>& b) {
    return {select(m, a.x, b.x), select(m, a.y, b.y), select(m, a.z, b.z)};
}
using V3 = V3N<kWidth>;

}  // namespace wt
