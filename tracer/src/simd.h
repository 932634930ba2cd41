// Eight doubles as one value (a packet's lanes), and masks of eight lanes. With AVX-512 a value is one
// register; without it, a plain array whose loops the compiler vectorises as far as the target allows.
// Written out because GCC's auto-vectoriser gave up on the shading loops (a loop-invariant branch or a
// gather was enough), leaving them scalar.
#pragma once
#include <cmath>
#include <cstdint>

#if defined(__AVX512F__)
#include <immintrin.h>
#endif

namespace wt {

using Mask = unsigned;  // bit k is lane k; only the low 8 bits are used

#if defined(__AVX512F__)

struct V {
    __m512d v;
    V() = default;
    V(__m512d x) : v(x) {}
    V(double x) : v(_mm512_set1_pd(x)) {}
    static V load(const double* p) { return _mm512_load_pd(p); }
    void store(double* p) const { _mm512_store_pd(p, v); }
    friend V operator+(V a, V b) { return _mm512_add_pd(a.v, b.v); }
    friend V operator-(V a, V b) { return _mm512_sub_pd(a.v, b.v); }
    friend V operator*(V a, V b) { return _mm512_mul_pd(a.v, b.v); }
    friend V operator/(V a, V b) { return _mm512_div_pd(a.v, b.v); }
    friend V operator-(V a) { return _mm512_xor_pd(a.v, _mm512_set1_pd(-0.0)); }
    friend Mask operator<(V a, V b) { return _mm512_cmp_pd_mask(a.v, b.v, _CMP_LT_OQ); }
    friend Mask operator<=(V a, V b) { return _mm512_cmp_pd_mask(a.v, b.v, _CMP_LE_OQ); }
    friend Mask operator>(V a, V b) { return _mm512_cmp_pd_mask(a.v, b.v, _CMP_GT_OQ); }
    friend Mask operator>=(V a, V b) { return _mm512_cmp_pd_mask(a.v, b.v, _CMP_GE_OQ); }
    friend Mask operator!=(V a, V b) { return _mm512_cmp_pd_mask(a.v, b.v, _CMP_NEQ_UQ); }
};
inline V sqrt(V a) { return _mm512_sqrt_pd(a.v); }
inline V abs(V a) { return _mm512_abs_pd(a.v); }
// min / max with the second operand on NaN, like the ternaries they replace (a < b ? a : b).
inline V min(V a, V b) { return _mm512_min_pd(a.v, b.v); }
inline V max(V a, V b) { return _mm512_max_pd(a.v, b.v); }
inline V select(Mask m, V a, V b) { return _mm512_mask_blend_pd(static_cast<__mmask8>(m), b.v, a.v); }
inline V fmsub(V a, V b, V c) { return _mm512_fmsub_pd(a.v, b.v, c.v); }  // a * b - c, rounded once
inline Mask isfinite(V a) {  // |a| < inf, false for NaN
    return _mm512_cmp_pd_mask(_mm512_abs_pd(a.v), _mm512_set1_pd(INFINITY), _CMP_LT_OQ);
}

#else

struct V {
    double v[8];
    V() = default;
    V(double x) { for (int k = 0; k < 8; ++k) v[k] = x; }
    static V load(const double* p) { V r; for (int k = 0; k < 8; ++k) r.v[k] = p[k]; return r; }
    void store(double* p) const { for (int k = 0; k < 8; ++k) p[k] = v[k]; }
#define WT_BIN(op) \
    friend V operator op(V a, V b) { V r; for (int k = 0; k < 8; ++k) r.v[k] = a.v[k] op b.v[k]; return r; }
    WT_BIN(+) WT_BIN(-) WT_BIN(*) WT_BIN(/)
#undef WT_BIN
    friend V operator-(V a) { V r; for (int k = 0; k < 8; ++k) r.v[k] = -a.v[k]; return r; }
#define WT_CMP(op) \
    friend Mask operator op(V a, V b) { Mask m = 0; for (int k = 0; k < 8; ++k) m |= Mask(a.v[k] op b.v[k]) << k; return m; }
    WT_CMP(<) WT_CMP(<=) WT_CMP(>) WT_CMP(>=) WT_CMP(!=)
#undef WT_CMP
};
inline V sqrt(V a) { V r; for (int k = 0; k < 8; ++k) r.v[k] = std::sqrt(a.v[k]); return r; }
inline V abs(V a) { V r; for (int k = 0; k < 8; ++k) r.v[k] = std::fabs(a.v[k]); return r; }
inline V min(V a, V b) { V r; for (int k = 0; k < 8; ++k) r.v[k] = a.v[k] < b.v[k] ? a.v[k] : b.v[k]; return r; }
inline V max(V a, V b) { V r; for (int k = 0; k < 8; ++k) r.v[k] = a.v[k] > b.v[k] ? a.v[k] : b.v[k]; return r; }
inline V select(Mask m, V a, V b) { V r; for (int k = 0; k < 8; ++k) r.v[k] = (m >> k) & 1u ? a.v[k] : b.v[k]; return r; }
inline V fmsub(V a, V b, V c) { V r; for (int k = 0; k < 8; ++k) r.v[k] = std::fma(a.v[k], b.v[k], -c.v[k]); return r; }
inline Mask isfinite(V a) { Mask m = 0; for (int k = 0; k < 8; ++k) m |= Mask(std::isfinite(a.v[k])) << k; return m; }

#endif

struct V3 {
    V x, y, z;
    V3() = default;
    V3(V a, V b, V c) : x(a), y(b), z(c) {}
    static V3 load(const double* a, const double* b, const double* c) { return {V::load(a), V::load(b), V::load(c)}; }
    static V3 splat(double a, double b, double c) { return {V(a), V(b), V(c)}; }
    void store(double* a, double* b, double* c) const { x.store(a); y.store(b); z.store(c); }
    friend V3 operator+(const V3& a, const V3& b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
    friend V3 operator-(const V3& a, const V3& b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
    friend V3 operator*(const V3& a, const V3& b) { return {a.x * b.x, a.y * b.y, a.z * b.z}; }
    friend V3 operator*(const V3& a, V s) { return {a.x * s, a.y * s, a.z * s}; }
};
inline V dot(const V3& a, const V3& b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
inline V3 cross(const V3& a, const V3& b) {
    return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}
inline V3 select(Mask m, const V3& a, const V3& b) { return {select(m, a.x, b.x), select(m, a.y, b.y), select(m, a.z, b.z)}; }

}  // namespace wt
