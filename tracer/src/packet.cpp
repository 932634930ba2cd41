#include "packet.h"

#include "simd.h"

namespace wt {
namespace {

// The tests run once per node or primitive visited: always inline them into the traversal loop.
#define WT_HOT inline __attribute__((always_inline))

constexpr double kInf = std::numeric_limits<double>::infinity();

// Slab test of one box against every lane; returns the lanes that may hit it before tmax. Each slab is
// one fused multiply-subtract, lo * inv - o * inv (oi holds o * inv). Its rounding error, about 1e-16 of
// |o| + |lo| along an axis, is covered by the 1e-12 relative padding of every box and by the far end's
// widening by 1e-12 of t, so the test stays conservative: a grazing hit is never lost.
template <int W>
WT_HOT Mask box_mask(const Aabb& bx, const V3N<W>& inv, const V3N<W>& oi, VN<W> tmax) {
    using V = VN<W>;
    V t0 = fmsub(V(bx.lo.x), inv.x, oi.x), t1 = fmsub(V(bx.hi.x), inv.x, oi.x);
    V lo = max(V(0.0), min(t0, t1)), hi = max(t0, t1);
    t0 = fmsub(V(bx.lo.y), inv.y, oi.y); t1 = fmsub(V(bx.hi.y), inv.y, oi.y);
    lo = max(lo, min(t0, t1)); hi = min(hi, max(t0, t1));
    t0 = fmsub(V(bx.lo.z), inv.z, oi.z); t1 = fmsub(V(bx.hi.z), inv.z, oi.z);
    lo = max(lo, min(t0, t1)); hi = min(hi, max(t0, t1));
    hi = min(hi * V(1 + 1e-12), tmax);
    return lo <= hi;
}

// Each test returns t per lane, +inf for a miss; the rules are in geometry.h.
template <int W>
WT_HOT VN<W> sphere_t(const Sphere& s, const V3N<W>& o, const V3N<W>& d) {
    using V = VN<W>;
    using V3 = V3N<W>;
    const V3 f = o - V3::splat(s.c.x, s.c.y, s.c.z);
    const V b = dot(f, d);
    const V3 perp = f - d * b;
    const V r2(s.r * s.r);
    const V disc = r2 - dot(perp, perp);
    const V c = dot(f, f) - r2;
    const V sq = sqrt(max(disc, V(0.0)));
    const V q = select(b > V(0.0), -b - sq, -b + sq);
    const V other = select(q != V(0.0), c / q, -b);
    const V t0 = min(q, other), t1 = max(q, other);
    const V t = select(t0 > V(0.0), t0, t1);
    return select((disc >= V(0.0)) & (t > V(0.0)), t, V(kInf));
}

template <int W>
WT_HOT VN<W> rect_t(const Rect& r, const V3N<W>& o, const V3N<W>& d, VN<W>& ua, VN<W>& ub) {
    using V = VN<W>;
    using V3 = V3N<W>;
    const V3 n = V3::splat(r.n.x, r.n.y, r.n.z), c = V3::splat(r.c.x, r.c.y, r.c.z);
    const V denom = dot(d, n);
    const V num = dot(c - o, n);
    const Mask facing = abs(denom) >= V(1e-14);  // else parallel to the plane: a miss
    const V t = num / select(facing, denom, V(1.0));
    const V3 q = o + d * t - c;
    ua = dot(q, V3::splat(r.u.x, r.u.y, r.u.z));
    ub = dot(q, V3::splat(r.v.x, r.v.y, r.v.z));
    const Mask ok = facing & (t > V(0.0)) & (abs(ua) <= V(r.hu)) & (abs(ub) <= V(r.hv));
    return select(ok, t, V(kInf));
}

template <int W>
WT_HOT VN<W> triangle_t(const Triangle& tri, const V3N<W>& o, const V3N<W>& d) {
    using V = VN<W>;
    using V3 = V3N<W>;
    const V3 e1 = V3::splat(tri.e1.x, tri.e1.y, tri.e1.z), e2 = V3::splat(tri.e2.x, tri.e2.y, tri.e2.z);
    const V3 pv = cross(d, e2);
    const V det = dot(e1, pv);
    const Mask nonzero = det != V(0.0);
    const V inv = V(1.0) / select(nonzero, det, V(1.0));
    const V3 tv = o - V3::splat(tri.v0.x, tri.v0.y, tri.v0.z);
    const V u = dot(tv, pv) * inv;
    const V3 qv = cross(tv, e1);
    const V v = dot(d, qv) * inv;
    const V t = dot(e2, qv) * inv;
    const Mask ok = nonzero & (u >= V(-kBarycentricSlack)) & (u <= V(1 + kBarycentricSlack)) &
                    (v >= V(-kBarycentricSlack)) & (u + v <= V(1 + kBarycentricSlack)) & (t > V(0.0)) &
                    isfinite(t);
    return select(ok, t, V(kInf));
}

// Depth-first over the flattened tree, near child first, for the W lanes of the packet from lane `off`.
// Closest hit: the lanes' tmax shrink as hits are found. Any hit: a lane leaves the packet at its first
// hit. Returns the lanes that hit something (as packet lanes).
template <bool AnyHit, int W>
Mask traverse(const Bvh& bvh, Packet& p, int off) {
    using V = VN<W>;
    using V3 = V3N<W>;
    constexpr Mask all = W >= 32 ? ~0u : (1u << W) - 1;
    Mask live = (p.active >> off) & all, hit = 0;
    if (!live) return 0;
    double *ox = p.ox + off, *oy = p.oy + off, *oz = p.oz + off, *dx = p.dx + off, *dy = p.dy + off,
           *dz = p.dz + off;
    // Only what the box tests need stays in registers; the primitive tests reload origins and directions.
    const V3 inv = V3::load(p.ix + off, p.iy + off, p.iz + off);
    const V3 oi = V3::load(ox, oy, oz) * inv;
    V tmax = V::load(p.tmax + off);
    uint32_t stack[kMaxBvhDepth];
    int sp = 0;
    uint32_t node = 0;
    while (true) {
        const BvhNode& nd = bvh.nodes[node];
        const Mask m = box_mask<W>(nd.box, inv, oi, tmax) & live;
        if (m) {
            if (nd.count == 0) {
                uint32_t first = node + 1, second = nd.first;
                // Near child first, by the direction of the first live lane (the rays are coherent).
                const int lane = __builtin_ctz(m);
                const double dd = nd.axis == 0 ? dx[lane] : (nd.axis == 1 ? dy[lane] : dz[lane]);
                if (dd < 0) std::swap(first, second);
                stack[sp++] = second;  // the build keeps the tree shallower than the stack
                node = first;
                continue;
            }
            const V3 o = V3::load(ox, oy, oz), d = V3::load(dx, dy, dz);
            for (uint32_t i = nd.first; i < nd.first + nd.count; ++i) {
                const Prim& pr = bvh.prims[i];
                V t, ua, ub;
                switch (pr.kind) {
                    case PrimKind::Sphere: t = sphere_t<W>(bvh.spheres[pr.index], o, d); break;
                    case PrimKind::Rect: t = rect_t<W>(bvh.rects[pr.index], o, d, ua, ub); break;
                    default: t = triangle_t<W>(bvh.triangles[pr.index], o, d); break;
                }
                const Mask closer = (t < tmax) & live;  // inactive and finished lanes have tmax = -1
                if (!closer) continue;
                hit |= closer;
                if (AnyHit) {
                    tmax = select(closer, V(-1.0), tmax);
                } else {
                    tmax = select(closer, t, tmax);
                    if (pr.kind == PrimKind::Rect) {
                        select(closer, ua, V::load(p.a + off)).store(p.a + off);
                        select(closer, ub, V::load(p.b + off)).store(p.b + off);
                    }
                    for (Mask b = closer; b; b &= b - 1) p.prim[off + __builtin_ctz(b)] = static_cast<int32_t>(i);
                }
            }
            if (AnyHit) {
                live &= ~hit;
                if (!live) break;
            }
        }
        if (sp == 0) break;
        node = stack[--sp];
    }
    if (!AnyHit) tmax.store(p.tmax + off);
    return hit << off;
}

// Small trees are traced 16 lanes at a time: few nodes, and a wide packet hides the latency of each.
// Deeper trees (meshes) go 8 lanes at a time, twice: there the box tests' throughput is the limit, and a
// half-packet whose rays have all finished stops early.
constexpr uint32_t kWideNodeLimit = 64;

template <bool AnyHit>
Mask trace_packet(const Bvh& bvh, Packet& p) {
    if (bvh.prims.empty()) return 0;
    if (kLanes == 8 || bvh.nodes.size() <= kWideNodeLimit) return traverse<AnyHit, kLanes>(bvh, p, 0);
    Mask hit = 0;
    for (int off = 0; off < kLanes; off += 8) hit |= traverse<AnyHit, 8>(bvh, p, off);
    return hit;
}

}  // namespace

void intersect_packet(const Bvh& bvh, Packet& p) { trace_packet<false>(bvh, p); }

Mask occluded_packet(const Bvh& bvh, Packet& p) { return trace_packet<true>(bvh, p); }

}  // namespace wt
