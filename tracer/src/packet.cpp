#include "packet.h"

#include <cmath>
#include <cstddef>

#include "simd.h"

namespace wt {
namespace {

// The tests run once per node or primitive visited: always inlined into the traversal loop (WT_INLINE,
// simd.h; its lambda form here).
#define WT_HOT_LAMBDA __attribute__((always_inline))

constexpr double kInf = std::numeric_limits<double>::infinity();

// The box tests run in single precision (boxes are floats, rounded outwards), on a float copy of each
// lane's ray: inverse direction inv, and oi = o * inv, so a slab is one fused b * inv - oi. Error bound:
// with u = 2^-24, the computed t of a slab differs from the exact one by at most about 3u |t| (rounding
// of inv and of the fused result) plus 2u |o . inv| per axis (oi is the float product of o rounded to
// float and inv: two roundings). The interval is widened by a relative kRelSlack on both ends and by the
// absolute slack 2^-20 (|oix| + |oiy| + |oiz|) per lane. Both are folded into the copy (float_rays), which
// adds a rounding of each: about 4u |t| + 3u |o . inv| in all, under margins of 4 and 5, so a ray that
// meets the double-precision box always passes. Far from the origin the slack grows with |o| and boxes
// are entered a little more often; never missed.
constexpr float kRelSlack = 1.0f / (1 << 20);

// The float copy of the packet's rays, with the slack folded in, so that a slab's entry and exit are one
// fused operation each and need no widening after:
//   r[0..2] = inv (1 - kRelSlack), r[3..5] = oi (1 - kRelSlack) + s: entry b r[a] - r[3 + a] = t (1 - kRelSlack) - s;
//   r[6..8] = inv (1 + kRelSlack), r[9..11] = oi (1 + kRelSlack) - s: exit t (1 + kRelSlack) + s;
//   r[12] = -s, the entry's floor (the widened 0),
// where s is the lane's absolute slack. Scaling by a positive factor commutes with the min and max of
// the slab test, so this is the widened interval of the unfolded test. The inverse direction is taken in
// float (rounding of d, then of 1 / d: within 2u of 1 / d). A component below 1e-30 (zero, for an
// axis-parallel ray) is replaced by +-1e-30, whose huge inverse keeps the slab test exact in effect: the
// slab is then either crossed everywhere or nowhere.
constexpr int kFloatRays = 13;
template <int W>
WT_INLINE void float_rays(const Packet& p, VF<W>* r) {
    using V = VN<W>;
    using F = VF<W>;
    F ab(0.0f), inv[3], oi[3];
    const double* o[3] = {p.ox, p.oy, p.oz};
    const double* d[3] = {p.dx, p.dy, p.dz};
    for (int a = 0; a < 3; ++a) {
        F df = float_nearest(V::load(d[a]));
        df = select(abs(df) < F(1e-30f), select(df < F(0.0f), F(-1e-30f), F(1e-30f)), df);
        inv[a] = F(1.0f) / df;
        oi[a] = float_nearest(V::load(o[a])) * inv[a];
        ab = ab + abs(oi[a]);
    }
    // The sum's own roundings (2u relative) are far inside the margin.
    const F slack = ab * F(1.0f / (1 << 20));
    for (int a = 0; a < 3; ++a) {
        r[a] = inv[a] * F(1 - kRelSlack);
        r[3 + a] = fmadd(oi[a], F(1 - kRelSlack), slack);
        r[6 + a] = inv[a] * F(1 + kRelSlack);
        r[9 + a] = fmsub(oi[a], F(1 + kRelSlack), slack);
    }
    r[12] = slack * F(-1.0f);
}

// Slab test of one box against every lane; returns the lanes that may hit it before tmax.
template <int W>
WT_INLINE Mask box_mask(const BvhNode& nd, const VF<W>* r, VF<W> tmax) {
    using F = VF<W>;
    F lo = r[12], hi = tmax;
    for (int a = 0; a < 3; ++a) {
        const F n0 = fmsub(F(nd.lo[a]), r[a], r[3 + a]), n1 = fmsub(F(nd.hi[a]), r[a], r[3 + a]);
        const F f0 = fmsub(F(nd.lo[a]), r[6 + a], r[9 + a]), f1 = fmsub(F(nd.hi[a]), r[6 + a], r[9 + a]);
        lo = max(lo, min(n0, n1));
        hi = min(hi, max(f0, f1));
    }
    return lo <= hi;
}

// The same test for a packet whose lanes share their direction signs (near[a] and far[a] pick lo or hi of
// axis a: offsets into the node's six floats): the near and far planes are known without a min and a
// max per axis, and the intervals meet by a shallower tree. Unordered compare: a NaN (only from an
// overflowing |o . inv|) enters the box, so the double-precision primitive test decides.
template <int W>
WT_INLINE Mask box_mask_ordered(const BvhNode& nd, const VF<W>* r, VF<W> tmax, const int* near, const int* far) {
    using F = VF<W>;
    const float* b = nd.lo;  // lo[0..2], then hi[0..2]
    static_assert(offsetof(BvhNode, hi) == offsetof(BvhNode, lo) + 3 * sizeof(float), "lo and hi adjacent");
    const F nx = fmsub(F(b[near[0]]), r[0], r[3]), fx = fmsub(F(b[far[0]]), r[6], r[9]);
    const F ny = fmsub(F(b[near[1]]), r[1], r[4]), fy = fmsub(F(b[far[1]]), r[7], r[10]);
    const F nz = fmsub(F(b[near[2]]), r[2], r[5]), fz = fmsub(F(b[far[2]]), r[8], r[11]);
    const F lo = max(max(nx, ny), max(nz, r[12]));
    const F hi = min(min(fx, fy), min(fz, tmax));
    return not_greater(lo, hi);
}

// Each test returns t per lane, +inf for a miss; the rules are in geometry.h.
template <int W>
WT_INLINE VN<W> sphere_t(const Sphere& s, const V3N<W>& o, const V3N<W>& d) {
    using V = VN<W>;
    using V3 = V3N<W>;
    const V3 f = o - V3::splat(s.c.x, s.c.y, s.c.z);
    const V b = dot(f, d);
    const V3 perp = f - d * b;
    const V r2(s.r * s.r);
    const V disc = r2 - dot(perp, perp);
    const V c = dot(f, f) - r2;
    // The square root and the division only for a packet with a lane that may hit: on the ray's line
    // (disc >= 0), and not with both roots behind (b > 0 and c > 0: q < 0, and c / q < 0 however rounded).
    if (!((disc >= V(0.0)) & ~((b > V(0.0)) & (c > V(0.0))))) return V(kInf);
    const V sq = sqrt(max(disc, V(0.0)));
    const V q = select(b > V(0.0), -b - sq, -b + sq);
    const V other = select(q != V(0.0), c / q, -b);
    const V t0 = min(q, other), t1 = max(q, other);
    const V t = select(t0 > V(0.0), t0, t1);
    return select((disc >= V(0.0)) & (t > V(0.0)), t, V(kInf));
}

// The division of a rectangle's t is its test's long operation, so the test first asks whether any lane's
// quotient num / den can land in (0, tmax) (rays leaving a wall's plane, most of a room's rays, cannot):
// num and den of one sign, and |num| <= tmax |den| widened by 2^-50 (the quotient's and the product's
// roundings are 2^-53 each; a |den| so small that the product could round to a subnormal always passes).
// A lane that fails this would fail the test on the quotient too, so when no lane passes, the division is
// skipped and the result is the same. NaN fails both.
template <int W>
WT_INLINE Mask may_land(const VN<W>& num, const VN<W>& den, const VN<W>& tmax) {
    using V = VN<W>;
    const V an = abs(num), ad = abs(den);
    const Mask same_sign = ((num > V(0.0)) & (den > V(0.0))) | ((num < V(0.0)) & (den < V(0.0)));
    return same_sign & ((an <= tmax * ad * V(1 + 0x1.0p-50)) | (ad < V(0x1.0p-900)));
}

template <int W>
WT_INLINE VN<W> rect_t(const Rect& r, const V3N<W>& o, const V3N<W>& d, const VN<W>& tmax, VN<W>& ua, VN<W>& ub) {
    using V = VN<W>;
    using V3 = V3N<W>;
    const V3 n = V3::splat(r.n.x, r.n.y, r.n.z), c = V3::splat(r.c.x, r.c.y, r.c.z);
    const V denom = dot(d, n);
    const V num = dot(c - o, n);
    const Mask facing = abs(denom) >= V(1e-14);  // else parallel to the plane: a miss
    if (!(facing & may_land(num, denom, tmax))) return V(kInf);
    const V t = num / select(facing, denom, V(1.0));
    const V3 q = o + d * t - c;
    ua = dot(q, V3::splat(r.u.x, r.u.y, r.u.z));
    ub = dot(q, V3::splat(r.v.x, r.v.y, r.v.z));
    const Mask ok = facing & (t > V(0.0)) & (abs(ua) <= V(r.hu)) & (abs(ub) <= V(r.hv));
    return select(ok, t, V(kInf));
}

// The lanes of live with (ad > 0) & (lo <= u <= hi) & (v >= lo) & (u + v <= hi). With AVX-512 each half
// is one chain of compares, each under the previous one's mask, so the bits stay in mask registers.
template <int W>
WT_INLINE Mask barycentric_inside(Mask live, const VN<W>& ad, const VN<W>& u, const VN<W>& v, const VN<W>& lo,
                               const VN<W>& hi) {
#if WT_AVX512
    if constexpr (W == 16) {
        __mmask8 k[2];
        for (int i = 0; i < 2; ++i) {
            __mmask8 m = _mm512_mask_cmp_pd_mask(static_cast<__mmask8>(live >> (8 * i)), ad.v[i], _mm512_setzero_pd(), _CMP_GT_OQ);
            m = _mm512_mask_cmp_pd_mask(m, u.v[i], lo.v[i], _CMP_GE_OQ);
            m = _mm512_mask_cmp_pd_mask(m, u.v[i], hi.v[i], _CMP_LE_OQ);
            m = _mm512_mask_cmp_pd_mask(m, v.v[i], lo.v[i], _CMP_GE_OQ);
            k[i] = _mm512_mask_cmp_pd_mask(m, _mm512_add_pd(u.v[i], v.v[i]), hi.v[i], _CMP_LE_OQ);
        }
        return _mm512_kunpackb(k[1], k[0]);
    }
#endif
    using V = VN<W>;
    return live & (ad > V(0.0)) & (u >= lo) & (u <= hi) & (v >= lo) & (u + v <= hi);
}

// The lanes of m with 0 < t < tmax (false for NaN; t = +inf fails against any tmax).
template <int W>
WT_INLINE Mask in_range(Mask m, const VN<W>& t, const VN<W>& tmax) {
#if WT_AVX512
    if constexpr (W == 16) {
        __mmask8 k[2];
        for (int i = 0; i < 2; ++i) {
            const __mmask8 pos = _mm512_mask_cmp_pd_mask(static_cast<__mmask8>(m >> (8 * i)), t.v[i], _mm512_setzero_pd(), _CMP_GT_OQ);
            k[i] = _mm512_mask_cmp_pd_mask(pos, t.v[i], tmax.v[i], _CMP_LT_OQ);
        }
        return _mm512_kunpackb(k[1], k[0]);
    }
#endif
    using V = VN<W>;
    return m & (t > V(0.0)) & (t < tmax);
}

// Moller-Trumbore with the division deferred: the barycentric tests compare u det and v det against
// |det| (signs folded in), and only lanes that pass pay for t = (t det) / det. Returns the lanes of live
// that hit closer than tmax, and their t.
template <int W>
WT_INLINE Mask triangle_hit(const Triangle& tri, const V3N<W>& o, const V3N<W>& d, const VN<W>& tmax, Mask live, VN<W>& t) {
    using V = VN<W>;
    using V3 = V3N<W>;
    const V3 e1 = V3::splat(tri.e1.x, tri.e1.y, tri.e1.z), e2 = V3::splat(tri.e2.x, tri.e2.y, tri.e2.z);
    const V3 pv = cross(d, e2);
    const V det = dot(e1, pv);
    const V sgn = select(det < V(0.0), V(-1.0), V(1.0));
    const V ad = det * sgn;  // |det|
    const V3 tv = o - V3::splat(tri.v0.x, tri.v0.y, tri.v0.z);
    const V u = dot(tv, pv) * sgn;
    const V3 qv = cross(tv, e1);
    const V v = dot(d, qv) * sgn;
    const V lo = V(-kBarycentricSlack) * ad, hi = V(1 + kBarycentricSlack) * ad;
    const Mask inside = barycentric_inside<W>(live, ad, u, v, lo, hi);
    if (!inside) return 0;
    t = dot(e2, qv) / det;
    return in_range<W>(inside, t, tmax);
}

// A leaf's primitives against the packet's live lanes: hits shrink tmax (closest hit) or mark the lane
// (any hit). Shared by the tree walk and the listed walk, so that both run the very same tests.
template <bool AnyHit, int W>
WT_INLINE void leaf_hits(const Bvh& bvh, const BvhNode& nd, Packet& p, Mask live, VN<W>& tmax, VF<W>& tmax_f,
                         Mask& hit) {
    using V = VN<W>;
    using V3 = V3N<W>;
    const V3 o = V3::load(p.ox, p.oy, p.oz), d = V3::load(p.dx, p.dy, p.dz);
    // A hit at t for primitive i: tmax, and for closest hits the record.
    auto record = [&](Mask closer, const V& t, uint32_t i) WT_HOT_LAMBDA {
        hit |= closer;
        if (AnyHit) {
            tmax = select(closer, V(-1.0), tmax);  // live drops these lanes below
        } else {
            tmax = select(closer, t, tmax);
            tmax_f = float_up(tmax);
            store_where(closer, static_cast<int32_t>(i), p.prim);
        }
    };
    if (nd.triangles_only) {  // meshes: the triangles sit at the prims' indices (bvh.cpp)
        for (uint32_t i = nd.first; i < nd.first + nd.count; ++i) {
            V t;  // inactive and finished lanes have tmax = -1
            const Mask closer = triangle_hit<W>(bvh.triangles[i], o, d, tmax, live, t);
            if (closer) record(closer, t, i);
        }
    } else {
        for (uint32_t i = nd.first; i < nd.first + nd.count; ++i) {
            const Prim& pr = bvh.prims[i];
            V t, ua, ub;
            Mask closer;
            switch (pr.kind) {
                case PrimKind::Sphere: t = sphere_t<W>(bvh.spheres[pr.index], o, d); closer = (t < tmax) & live; break;
                case PrimKind::Rect: t = rect_t<W>(bvh.rects[pr.index], o, d, tmax, ua, ub); closer = (t < tmax) & live; break;
                default: closer = triangle_hit<W>(bvh.triangles[pr.index], o, d, tmax, live, t); break;
            }
            if (!closer) continue;
            if (!AnyHit && pr.kind == PrimKind::Rect) {
                select(closer, ua, V::load(p.a)).store(p.a);
                select(closer, ub, V::load(p.b)).store(p.b);
            }
            record(closer, t, i);
        }
    }
}

// The packet's direction signs as the float inverse has them (a -1e-50 component is +1e30 there): bit a of
// negative for axis a (by one lane's signs when they are mixed), each axis's near and far plane as offsets
// into a node's six floats, and whether the live lanes all share their signs.
template <int W>
WT_INLINE bool direction_signs(const VF<W>* r, Mask live, unsigned& negative, int* near, int* far) {
    bool ordered = true;
    negative = 0;
    for (int a = 0; a < 3; ++a) {
        const Mask neg = (r[a] < VF<W>(0.0f)) & live;
        ordered = ordered && (neg == 0 || neg == live);
        negative |= unsigned(neg != 0) << a;
        near[a] = neg ? 3 + a : a;
        far[a] = neg ? a : 3 + a;
    }
    return ordered;
}

// Depth-first over the flattened tree, near child first, for all lanes of the packet.
// Closest hit: the lanes' tmax shrink as hits are found. Any hit: a lane leaves the packet at its first
// hit. Returns the lanes that hit something (as packet lanes).
// Ordered: the walk for packets whose lanes share their direction signs (nearly all); the other, for the
// rest, is taken when the signs turn out mixed.
template <bool AnyHit, int W, bool Ordered = true>
Mask traverse(const Bvh& bvh, Packet& p) {
    using V = VN<W>;
    constexpr Mask all = W >= 32 ? ~0u : (1u << W) - 1;
    Mask live = p.active & all, hit = 0;
    if (!live || bvh.prims.empty()) return 0;
    // Only what the box tests need stays in registers; the primitive tests reload origins and directions.
    VF<W> r[kFloatRays];
    float_rays<W>(p, r);
    V tmax = V::load(p.tmax);
    VF<W> tmax_f = float_up(tmax);
    unsigned negative;
    int near[3], far[3];
    const bool ordered = direction_signs<W>(r, live, negative, near, far);
    if constexpr (Ordered) {
        if (!ordered) return traverse<AnyHit, W, false>(bvh, p);
    }
    if (!ordered) {  // mixed signs: near child by one lane's signs
        const int lane0 = __builtin_ctz(live);
        negative = unsigned(p.dx[lane0] < 0) | unsigned(p.dy[lane0] < 0) << 1 | unsigned(p.dz[lane0] < 0) << 2;
    }
    uint32_t stack[kMaxBvhDepth];
    int sp = 0;
    uint32_t node = 0;
    while (true) {
        const BvhNode& nd = bvh.nodes[node];
        const Mask m = (Ordered ? box_mask_ordered<W>(nd, r, tmax_f, near, far) : box_mask<W>(nd, r, tmax_f)) & live;
        if (m) {
            if (nd.count == 0) {
                // Near child first, by the direction signs of one lane (the rays are coherent); selects,
                // not branches: the split axis changes from node to node.
                const bool swap = (negative >> nd.axis) & 1u;
                const uint32_t near = swap ? nd.first : node + 1, far = swap ? node + 1 : nd.first;
                stack[sp++] = far;  // the build keeps the tree shallower than the stack
                node = near;
                continue;
            }
            leaf_hits<AnyHit, W>(bvh, nd, p, live, tmax, tmax_f, hit);
            if (AnyHit) {
                live &= ~hit;
                if (!live) break;
            }
        }
        if (sp == 0) break;
        node = stack[--sp];
    }
    if (!AnyHit) tmax.store(p.tmax);
    return hit;
}

// The closest-hit walk through a frustum's list of leaves (frustum_leaves), for a packet whose lanes share
// their direction signs with the list's octant; false (nothing done) for any other packet. Each leaf meets
// the very box test and primitive tests that the tree walk would give it, in the same order. The tree walk
// would reach a leaf only if every box above it passed, but those boxes contain the leaf's box and were
// tested with a tmax at least as large, and the float test is monotone in both: so it passes the same
// leaves. The boxes left out of the list hold nothing any of these rays can hit.
template <int W>
bool traverse_listed(const Bvh& bvh, Packet& p, const LeafList& list) {
    using V = VN<W>;
    constexpr Mask all = W >= 32 ? ~0u : (1u << W) - 1;
    Mask live = p.active & all, hit = 0;
    if (!live || bvh.prims.empty()) return true;
    VF<W> r[kFloatRays];
    float_rays<W>(p, r);
    // Monotone while every term of the float copy is finite, so that no slab term is NaN: a slack
    // (r[12] = -slack, float_rays) of at most 1e30 bounds every |o . inv| by about 1e36. Else the tree walk.
    if ((r[12] < VF<W>(-1e30f)) & live) return false;
    unsigned negative;
    int near[3], far[3];
    if (!direction_signs<W>(r, live, negative, near, far) || negative != list.negative) return false;
    V tmax = V::load(p.tmax);
    VF<W> tmax_f = float_up(tmax);
    for (const uint32_t leaf : list.leaves) {
        const BvhNode& nd = bvh.nodes[leaf];
        if (box_mask_ordered<W>(nd, r, tmax_f, near, far) & live) leaf_hits<false, W>(bvh, nd, p, live, tmax, tmax_f, hit);
    }
    tmax.store(p.tmax);
    return true;
}

}  // namespace

void intersect_packet(const Bvh& bvh, Packet& p) { traverse<false, kLanes>(bvh, p); }

Mask occluded_packet(const Bvh& bvh, Packet& p) { return traverse<true, kLanes>(bvh, p); }

void intersect_packet_listed(const Bvh& bvh, Packet& p, const LeafList& list) {
    if (list.tree) {
        traverse<false, kLanes>(bvh, p);
    } else if (!list.leaves.empty()) {  // else the sky: every lane misses, whatever its octant (finish() made the records)
        if (!traverse_listed<kLanes>(bvh, p, list)) traverse<false, kLanes>(bvh, p);
    }
}

namespace {

// The four side planes through the eye of a quadrilateral of directions, normals inwards, and the test of
// a box against them: a box is out when its corner furthest along a normal lies behind that plane by more
// than a margin. The margin is 1e-7 of the scene's extent, its distance from the eye and its coordinates'
// magnitudes along the normal: far more than the rounding of the rays, of the box and of the primitive
// tests, and than the triangle test's slack (geometry.h, about 1e-12), so that no ray through the
// quadrilateral can hit anything in a box that is out. Boxes are floats, exact in double.
struct Frustum {
    alignas(32) double n[3][4], t[4];
#if WT_AVX512 || WT_AVX2
    __m256d nx, ny, nz, th, px, py, pz;
#endif
    Frustum(const Bvh& bvh, const Vec3& eye, const Vec3 (&corners)[4]) {
        const Vec3 mid = corners[0] + corners[1] + corners[2] + corners[3];
        const BvhNode& root = bvh.nodes[0];
        for (int k = 0; k < 4; ++k) {
            Vec3 c = cross(corners[k], corners[(k + 1) % 4]);
            if (dot(c, mid) < 0) c = -c;
            double margin = 0;
            for (int a = 0; a < 3; ++a)
                margin += std::fabs(c[a]) * (std::fabs(root.lo[a] - eye[a]) + std::fabs(root.hi[a] - eye[a]) +
                                             std::fabs(root.lo[a]) + std::fabs(root.hi[a]) + std::fabs(eye[a]));
            n[0][k] = c.x; n[1][k] = c.y; n[2][k] = c.z;
            t[k] = dot(c, eye) - 1e-7 * margin;
        }
#if WT_AVX512 || WT_AVX2
        nx = _mm256_load_pd(n[0]); ny = _mm256_load_pd(n[1]); nz = _mm256_load_pd(n[2]);
        th = _mm256_load_pd(t);
        const __m256d zero = _mm256_setzero_pd();
        px = _mm256_cmp_pd(nx, zero, _CMP_GE_OQ); py = _mm256_cmp_pd(ny, zero, _CMP_GE_OQ);
        pz = _mm256_cmp_pd(nz, zero, _CMP_GE_OQ);
#endif
    }
    WT_INLINE bool inside(const BvhNode& nd) const {
#if WT_AVX512 || WT_AVX2
        const __m256d x = _mm256_blendv_pd(_mm256_set1_pd(nd.lo[0]), _mm256_set1_pd(nd.hi[0]), px);
        const __m256d y = _mm256_blendv_pd(_mm256_set1_pd(nd.lo[1]), _mm256_set1_pd(nd.hi[1]), py);
        const __m256d z = _mm256_blendv_pd(_mm256_set1_pd(nd.lo[2]), _mm256_set1_pd(nd.hi[2]), pz);
        const __m256d sdist = _mm256_fmadd_pd(nx, x, _mm256_fmadd_pd(ny, y, _mm256_mul_pd(nz, z)));
        return _mm256_movemask_pd(_mm256_cmp_pd(sdist, th, _CMP_LT_OQ)) == 0;
#else
        for (int k = 0; k < 4; ++k) {
            double sdist = 0;
            for (int a = 0; a < 3; ++a) sdist += n[a][k] * (n[a][k] >= 0 ? nd.hi[a] : nd.lo[a]);
            if (sdist < t[k]) return false;
        }
        return true;
#endif
    }
};

}  // namespace

void frustum_leaves(const Bvh& bvh, const Vec3& eye, const Vec3 (&corners)[4], unsigned negative, int max_nodes,
                    int max_leaves, LeafList& out) {
    out.leaves.clear();
    out.negative = negative;
    out.tree = false;
    if (bvh.prims.empty()) return;
    const Frustum f(bvh, eye, corners);
    uint32_t stack[kMaxBvhDepth];
    int sp = 0;
    uint32_t node = 0;
    for (int visited = 1;; ++visited) {
        if (visited > max_nodes || static_cast<int>(out.leaves.size()) > max_leaves) {
            out.leaves.clear();
            out.tree = true;
            return;
        }
        const BvhNode& nd = bvh.nodes[node];
        if (f.inside(nd)) {
            if (nd.count == 0) {
                const bool swap = (negative >> nd.axis) & 1u;
                stack[sp++] = swap ? node + 1 : nd.first;
                node = swap ? nd.first : node + 1;
                continue;
            }
            out.leaves.push_back(node);
        }
        if (sp == 0) break;
        node = stack[--sp];
    }
}

void filter_leaves(const Bvh& bvh, const Vec3& eye, const Vec3 (&corners)[4], const LeafList& from, int max_leaves,
                   LeafList& out) {
    out.leaves.clear();
    out.negative = from.negative;
    out.tree = from.tree;
    if (from.leaves.empty()) return;
    const Frustum f(bvh, eye, corners);
    for (const uint32_t leaf : from.leaves)
        if (f.inside(bvh.nodes[leaf])) out.leaves.push_back(leaf);
    if (static_cast<int>(out.leaves.size()) > max_leaves) {
        out.leaves.clear();
        out.tree = true;
    }
}

}  // namespace wt
