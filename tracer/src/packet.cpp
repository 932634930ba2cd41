#include "packet.h"

#if defined(__AVX512F__)
#include <immintrin.h>
#endif

namespace wt {
namespace {

inline double mn(double a, double b) { return a < b ? a : b; }
inline double mx(double a, double b) { return a > b ? a : b; }

// Slab test of one box against every lane; returns a bit mask of lanes that may hit it before tmax.
#if defined(__AVX512F__)
// With AVX-512 the eight lanes are one register and the compare gives the mask directly (the portable
// loop below spent a third of the time of mesh scenes turning booleans into bits).
inline unsigned box_mask(const Aabb& bx, const Packet& p) {
    auto axis = [](double lo_b, double hi_b, const double* o, const double* inv, __m512d& lo, __m512d& hi) {
        __m512d oo = _mm512_load_pd(o), ii = _mm512_load_pd(inv);
        __m512d t0 = _mm512_mul_pd(_mm512_sub_pd(_mm512_set1_pd(lo_b), oo), ii);
        __m512d t1 = _mm512_mul_pd(_mm512_sub_pd(_mm512_set1_pd(hi_b), oo), ii);
        lo = _mm512_max_pd(lo, _mm512_min_pd(t0, t1));
        hi = _mm512_min_pd(hi, _mm512_max_pd(t0, t1));
    };
    __m512d lo = _mm512_setzero_pd();
    __m512d hi = _mm512_set1_pd(std::numeric_limits<double>::infinity());
    axis(bx.lo.x, bx.hi.x, p.ox, p.ix, lo, hi);
    axis(bx.lo.y, bx.hi.y, p.oy, p.iy, lo, hi);
    axis(bx.lo.z, bx.hi.z, p.oz, p.iz, lo, hi);
    hi = _mm512_min_pd(_mm512_mul_pd(hi, _mm512_set1_pd(1 + 1e-12)), _mm512_load_pd(p.tmax));
    return static_cast<unsigned>(_mm512_cmp_pd_mask(lo, hi, _CMP_LE_OQ));
}
#else
inline unsigned box_mask(const Aabb& bx, const Packet& p) {
    alignas(64) double hit[kLanes];
    for (int k = 0; k < kLanes; ++k) {
        double t0 = (bx.lo.x - p.ox[k]) * p.ix[k], t1 = (bx.hi.x - p.ox[k]) * p.ix[k];
        double lo = mn(t0, t1), hi = mx(t0, t1);
        t0 = (bx.lo.y - p.oy[k]) * p.iy[k]; t1 = (bx.hi.y - p.oy[k]) * p.iy[k];
        lo = mx(lo, mn(t0, t1)); hi = mn(hi, mx(t0, t1));
        t0 = (bx.lo.z - p.oz[k]) * p.iz[k]; t1 = (bx.hi.z - p.oz[k]) * p.iz[k];
        lo = mx(lo, mn(t0, t1)); hi = mn(hi, mx(t0, t1));
        lo = mx(lo, 0.0);
        hi = mn(hi * (1 + 1e-12), p.tmax[k]);
        hit[k] = lo <= hi ? 1.0 : 0.0;
    }
    unsigned m = 0;
    for (int k = 0; k < kLanes; ++k) m |= static_cast<unsigned>(hit[k] != 0) << k;
    return m;
}
#endif

// Each test writes t (or +inf for a miss) per lane; the caller keeps the nearer ones.
inline void sphere_lanes(const Sphere& s, const Packet& p, double* t) {
    for (int k = 0; k < kLanes; ++k) {
        double fx = p.ox[k] - s.c.x, fy = p.oy[k] - s.c.y, fz = p.oz[k] - s.c.z;
        double b = fx * p.dx[k] + fy * p.dy[k] + fz * p.dz[k];
        double px = fx - p.dx[k] * b, py = fy - p.dy[k] * b, pz = fz - p.dz[k] * b;
        double disc = s.r * s.r - (px * px + py * py + pz * pz);
        double c = fx * fx + fy * fy + fz * fz - s.r * s.r;
        double sq = std::sqrt(mx(disc, 0.0));
        double q = b > 0 ? -b - sq : -b + sq;
        double other = q != 0 ? c / q : -b;
        double t0 = mn(q, other), t1 = mx(q, other);
        double tt = t0 > 0 ? t0 : t1;
        t[k] = (disc >= 0 && tt > 0) ? tt : std::numeric_limits<double>::infinity();
    }
}

inline void rect_lanes(const Rect& r, const Packet& p, double* t, double* ua, double* ub) {
    for (int k = 0; k < kLanes; ++k) {
        double denom = p.dx[k] * r.n.x + p.dy[k] * r.n.y + p.dz[k] * r.n.z;
        double num = (r.c.x - p.ox[k]) * r.n.x + (r.c.y - p.oy[k]) * r.n.y + (r.c.z - p.oz[k]) * r.n.z;
        double adenom = std::fabs(denom);
        double tt = num / (adenom >= 1e-14 ? denom : 1.0);
        double qx = p.ox[k] + p.dx[k] * tt - r.c.x, qy = p.oy[k] + p.dy[k] * tt - r.c.y,
               qz = p.oz[k] + p.dz[k] * tt - r.c.z;
        double a = qx * r.u.x + qy * r.u.y + qz * r.u.z;
        double b = qx * r.v.x + qy * r.v.y + qz * r.v.z;
        bool ok = (adenom >= 1e-14) & (tt > 0) & (std::fabs(a) <= r.hu) & (std::fabs(b) <= r.hv);
        t[k] = ok ? tt : std::numeric_limits<double>::infinity();
        ua[k] = a;
        ub[k] = b;
    }
}

inline void triangle_lanes(const Triangle& tri, const Packet& p, double* t) {
    for (int k = 0; k < kLanes; ++k) {
        double pvx = p.dy[k] * tri.e2.z - p.dz[k] * tri.e2.y;
        double pvy = p.dz[k] * tri.e2.x - p.dx[k] * tri.e2.z;
        double pvz = p.dx[k] * tri.e2.y - p.dy[k] * tri.e2.x;
        double det = tri.e1.x * pvx + tri.e1.y * pvy + tri.e1.z * pvz;
        bool ok = det != 0;
        double inv = 1.0 / (ok ? det : 1.0);
        double tx = p.ox[k] - tri.v0.x, ty = p.oy[k] - tri.v0.y, tz = p.oz[k] - tri.v0.z;
        double u = (tx * pvx + ty * pvy + tz * pvz) * inv;
        double qx = ty * tri.e1.z - tz * tri.e1.y, qy = tz * tri.e1.x - tx * tri.e1.z, qz = tx * tri.e1.y - ty * tri.e1.x;
        double v = (p.dx[k] * qx + p.dy[k] * qy + p.dz[k] * qz) * inv;
        double tt = (tri.e2.x * qx + tri.e2.y * qy + tri.e2.z * qz) * inv;
        ok = ok && u >= -kBarycentricSlack && u <= 1 + kBarycentricSlack && v >= -kBarycentricSlack &&
             u + v <= 1 + kBarycentricSlack && tt > 0 && std::isfinite(tt);
        t[k] = ok ? tt : std::numeric_limits<double>::infinity();
    }
}

template <bool AnyHit>
void traverse(const Bvh& bvh, Packet& p, int32_t* occluded) {
    if (bvh.prims.empty()) return;
    uint32_t stack[128];
    int sp = 0;
    uint32_t node = 0;
    unsigned live = (1u << p.n) - 1;
    alignas(64) double t[kLanes], ua[kLanes], ub[kLanes];
    while (true) {
        const BvhNode& nd = bvh.nodes[node];
        unsigned m = box_mask(nd.box, p) & live;
        if (m) {
            if (nd.count == 0) {
                uint32_t first = node + 1, second = nd.first;
                // Near child first, by the direction of the first live lane (the rays are coherent).
                int lane = __builtin_ctz(m);
                double d = nd.axis == 0 ? p.dx[lane] : (nd.axis == 1 ? p.dy[lane] : p.dz[lane]);
                if (d < 0) std::swap(first, second);
                if (sp < 128) stack[sp++] = second;
                node = first;
                continue;
            }
            for (uint32_t i = nd.first; i < nd.first + nd.count; ++i) {
                const Prim& pr = bvh.prims[i];
                switch (pr.kind) {
                    case PrimKind::Sphere: sphere_lanes(bvh.spheres[pr.index], p, t); break;
                    case PrimKind::Rect: rect_lanes(bvh.rects[pr.index], p, t, ua, ub); break;
                    case PrimKind::Triangle: triangle_lanes(bvh.triangles[pr.index], p, t); break;
                }
                for (int k = 0; k < kLanes; ++k) {
                    bool closer = t[k] < p.tmax[k];
                    if (AnyHit) {
                        occluded[k] |= closer;
                    } else {
                        p.tmax[k] = closer ? t[k] : p.tmax[k];
                        p.prim[k] = closer ? static_cast<int32_t>(i) : p.prim[k];
                        p.a[k] = closer ? ua[k] : p.a[k];
                        p.b[k] = closer ? ub[k] : p.b[k];
                    }
                }
            }
            if (AnyHit) {
                for (int k = 0; k < p.n; ++k)
                    if (occluded[k]) { live &= ~(1u << k); p.tmax[k] = -1; }
                if (!live) return;
            }
        }
        if (sp == 0) break;
        node = stack[--sp];
    }
}

}  // namespace

void intersect_packet(const Bvh& bvh, Packet& p) { traverse<false>(bvh, p, nullptr); }

void occluded_packet(const Bvh& bvh, Packet& p, int32_t* occluded) {
    for (int k = 0; k < kLanes; ++k) occluded[k] = 0;
    traverse<true>(bvh, p, occluded);
}

}  // namespace wt
