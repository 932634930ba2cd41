// The tile tracer behind render() (render.cpp) and explain() (explain.cpp): the Whitted ray tree, traced a
// packet at a time (a tile's pixels and their samples are pixels.h, TileRenderer, built on this). Each of
// the two files instantiates it once: render.cpp TileRenderer<false>, explain.cpp TileRenderer<true> (the
// recording build). The render's translation unit is then the same whether the
// recorder is compiled in or not (reports/bench.py compares the two builds).
//
// A packet holds kLanes camera samples of one tile (neighbouring sub-pixel points, so its rays are
// coherent). The packet is intersected, shaded lane by lane in vector loops, and its children are packets
// too: one shadow packet per light, one packet of reflected and one of refracted rays. Lane k of every
// packet in the tree belongs to the same camera sample, so radiance is summed straight into that sample's
// lane: no queues, no scatter. Lanes that do not take a branch are masked off (their packet may be
// sparse, which costs less than gathering rays into new packets). The sum, the depth rule and the order
// of work inside a tile are fixed: bit-identical images for any thread count.
#pragma once
#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <thread>
#include <type_traits>

#include "camera.h"
#include "packet.h"
#include "scene.h"
#include "simd.h"

namespace wt {
namespace {

constexpr double kInvPi = 0.31830988618379067154;

// A checkerboard's square at rectangle coordinates (a, b), counted from the (-u, -v) corner: 1 exactly on
// odd squares (albedo1), for one lane (double) or a packet (V), by the same operations. The parity is taken
// in double (a tiny square makes indices far beyond any integer type), as fmod(|i| + |j|, 2) would give it
// but without the library call, which showed in profiles of checker scenes: every step is exact for an
// integer sum; above 2^53 every double is even, and Inf or NaN gives NaN (not odd).
template <class T>
inline T checker_parity(const T& a, const T& b, double hu, double hv, double square) {
    using std::floor;
    using std::abs;
    const T i = floor((a + T(hu)) / T(square)), j = floor((b + T(hv)) / T(square));
    const T v = abs(i) + abs(j);
    return v - T(2.0) * floor(v * T(0.5));
}

// A packet of rays with the weight each carries: the product of the specular weights from the camera.
struct alignas(64) Rays {
    Packet p;
    double w[3][kLanes];
};

// What the tree adds up for the kLanes camera samples of one packet.
struct alignas(64) Samples {
    double L[3][kLanes];
    double C[kComponents][3][kLanes];  // L split by the first specular event of the path (scene.h)
    double occluded[kLanes];   // lights occluded at the camera ray's own (diffuse) hit
    int32_t shape[kLanes], material[kLanes];  // first hit, -1 for a miss
    int32_t spent[kLanes];                     // reflected and refracted rays this sample has spawned
    unsigned reflection, refraction;           // lanes to which a reflected / refracted ray contributed
    unsigned used = 0;  // components (bit q) this packet's tree added to: only those are summed and cleared
};

inline int popcount(unsigned m) { return __builtin_popcount(m); }

// kRecord: the explain build of the same code, which also records one lane's ray tree (scene.h). The
// render uses TileTracer<false>, where every recording statement is compiled out.
template <bool kRecord>
struct TileTracer {
    const SceneData& s;
    RayCounts counts;
    std::vector<std::array<Rays, 2>> children;  // per depth: the reflected and the refracted packet
    Rays camera;
    Packet shadow;
    Samples acc;
    const LeafList* cam_list = nullptr;  // the camera packet's frustum leaves (pixels.h), or none: the tree

    // Recording (kRecord only): the lane being recorded (-1: none in this packet), the node recorded at each
    // depth of the current branch, and each depth's pending child factors (reflected, refracted).
    Recording* rec = nullptr;
    int rec_lane = -1;
    std::vector<int> rec_at;
    std::vector<std::array<std::array<double, 3>, 2>> rec_factor;

    explicit TileTracer(const SceneData& scene)
        : s(scene), children(static_cast<size_t>(std::max(0, scene.settings.max_depth)) + 1) {
        std::memset(acc.C, 0, sizeof(acc.C));  // kept zero outside the components a packet uses
        if constexpr (kRecord) {
            rec_at.assign(children.size() + 1, -1);
            rec_factor.resize(children.size() + 1);
        }
    }

    bool recording(Mask lanes) const {
        if constexpr (kRecord) return rec_lane >= 0 && ((lanes >> rec_lane) & 1u);
        return false;
    }

    NodeRecord& new_node(NodeKind kind, int depth, const Packet& p, const double* w3) {
        const int k = rec_lane;
        NodeRecord n{};
        n.parent = depth > 0 ? rec_at[depth - 1] : -1;
        n.depth = depth;
        n.kind = kind;
        n.status = NodeStatus::Missed;
        n.o[0] = p.ox[k]; n.o[1] = p.oy[k]; n.o[2] = p.oz[k];
        n.d[0] = p.dx[k]; n.d[1] = p.dy[k]; n.d[2] = p.dz[k];
        n.tmax = p.tmax[k];
        for (int ch = 0; ch < 3; ++ch) {
            n.weight[ch] = w3[ch];
            n.factor[ch] = 1.0;
        }
        rec->nodes.push_back(n);
        return rec->nodes.back();
    }

    Vec3 albedo_at(const Material& m, int32_t prim, double a, double b) const {
        if (m.kind != MatKind::Checker) return m.albedo0;
        const Rect& r = s.bvh.rects[s.bvh.prims[prim].index];
        return checker_parity(a, b, r.hu, r.hv, m.square) == 1.0 ? m.albedo1 : m.albedo0;  // corner square: albedo0
    }

    // Shades one packet at the given depth: background for misses, ambient and one shadow packet per light
    // for diffuse hits, and the reflected and refracted packets (traced recursively) for specular hits.
    void trace(Rays& r, int depth, int comp, NodeKind kind) {
        Packet& p = r.p;
        p.finish();
        int node = -1;
        if constexpr (kRecord) {
            if (recording(p.active)) {
                const double w3[3] = {r.w[0][rec_lane], r.w[1][rec_lane], r.w[2][rec_lane]};
                NodeRecord& n = new_node(kind, depth, p, w3);
                node = static_cast<int>(rec->nodes.size()) - 1;
                rec_at[depth] = node;
                if (depth > 0) {
                    const auto& f = rec_factor[depth - 1][kind == NodeKind::Refracted ? 1 : 0];
                    for (int ch = 0; ch < 3; ++ch) n.factor[ch] = f[ch];
                }
            }
        }
        if (kind == NodeKind::Camera && cam_list) intersect_packet_listed(s.bvh, p, *cam_list);
        else intersect_packet(s.bvh, p);
        // Per-lane lookups (primitive, material, normal) are a gather; the arithmetic after it is done on all
        // lanes at once, and each result is kept only for the lanes it belongs to.
        const V3 o = V3::load(p.ox, p.oy, p.oz), d = V3::load(p.dx, p.dy, p.dz);
        const V t = V::load(p.tmax);
        const V3 h = o + d * t;  // hit points
        alignas(64) double hx[kLanes], hy[kLanes], hz[kLanes];
        alignas(64) double nx[kLanes], ny[kLanes], nz[kLanes], c0[kLanes], c1[kLanes], c2[kLanes];
        alignas(64) double ior_in[kLanes], ior_out[kLanes];
        V3 n, c;  // per lane: the normal and the albedo; and the indices of refraction
        V n_in, n_out;
        Mask diffuse = 0, mirror = 0, glass = 0, missed = 0;
        const int32_t first = p.active ? p.prim[__builtin_ctz(p.active)] : -1;
        Mask gather = p.active;
        if (first < 0 && (lanes_equal(p.prim, -1) & p.active) == p.active) {
            // Every lane missed (the sky; a third of the knot's camera packets): the background alone.
            missed = p.active;
            gather = 0;
            n = V3::splat(0, 0, 1);
            c = V3::splat(0, 0, 0);
            n_in = n_out = V(1.0);
        } else if (first >= 0 && (lanes_equal(p.prim, first) & p.active) == p.active) {
            // Every lane on one flat primitive (most packets on meshes, walls and floors): one lookup; a
            // checkerboard's squares for all lanes at once (the per-lane albedo_at, vectorised: the same
            // operations, so the same albedo).
            const Prim& prim = s.bvh.prims[first];
            const Material& m = s.materials[s.shape_material[prim.shape]];
            if (prim.kind != PrimKind::Sphere && (m.kind != MatKind::Checker || prim.kind == PrimKind::Rect)) {
                const Vec3 pn =
                    prim.kind == PrimKind::Rect ? s.bvh.rects[prim.index].n : s.bvh.triangle_normal(prim.index);
                n = V3::splat(pn.x, pn.y, pn.z);
                if (m.kind == MatKind::Checker) {
                    const Rect& rc = s.bvh.rects[prim.index];
                    const V parity = checker_parity(V::load(p.a), V::load(p.b), rc.hu, rc.hv, m.square);
                    const Mask odd = ~(parity != V(1.0));  // NaN: not odd
                    const V3 a0 = V3::splat(m.albedo0.x, m.albedo0.y, m.albedo0.z);
                    const V3 a1 = V3::splat(m.albedo1.x, m.albedo1.y, m.albedo1.z);
                    c = select(odd, a1, a0);
                } else {
                    c = V3::splat(m.albedo0.x, m.albedo0.y, m.albedo0.z);
                }
                const bool is_glass = m.kind == MatKind::Glass;
                n_in = V(is_glass ? m.ior_inside : 1.0);
                n_out = V(is_glass ? m.ior_outside : 1.0);
                switch (m.kind) {
                    case MatKind::Mirror: mirror = p.active; break;
                    case MatKind::Glass: glass = p.active; break;
                    default: diffuse = p.active; break;
                }
                if (depth == 0) {
                    for (int k = 0; k < kLanes; ++k) {
                        const bool on = (p.active >> k) & 1u;
                        acc.shape[k] = on ? static_cast<int32_t>(prim.shape) : acc.shape[k];
                        acc.material[k] = on ? static_cast<int32_t>(m.kind) : acc.material[k];
                    }
                }
                gather = 0;
            }
        }
        if (gather) {  // lane by lane; misses and inactive lanes keep harmless values
            h.store(hx, hy, hz);
            for (int k = 0; k < kLanes; ++k) {
                nx[k] = ny[k] = 0; nz[k] = 1; c0[k] = c1[k] = c2[k] = 0; ior_in[k] = ior_out[k] = 1;
            }
            // Neighbouring lanes often share a primitive: its lookups (and a flat one's normal) are made once.
            int32_t last = -1;
            const Prim* lp = nullptr;
            const Material* lm = nullptr;
            Vec3 ln{};
            for (Mask lanes = gather; lanes; lanes &= lanes - 1) {
                const int k = __builtin_ctz(lanes);
                if (p.prim[k] < 0) { missed |= 1u << k; continue; }
                if (p.prim[k] != last) {
                    last = p.prim[k];
                    lp = &s.bvh.prims[last];
                    lm = &s.materials[s.shape_material[lp->shape]];
                    if (lp->kind == PrimKind::Rect) ln = s.bvh.rects[lp->index].n;
                    else if (lp->kind == PrimKind::Triangle) ln = s.bvh.triangle_normal(lp->index);
                }
                const Prim& prim = *lp;
                const Material& m = *lm;
                if (depth == 0) {
                    acc.shape[k] = static_cast<int32_t>(prim.shape);
                    acc.material[k] = static_cast<int32_t>(m.kind);
                }
                const Vec3 nk = prim.kind == PrimKind::Sphere
                                    ? normalize(Vec3{hx[k], hy[k], hz[k]} - s.bvh.spheres[prim.index].c)
                                    : ln;
                nx[k] = nk.x; ny[k] = nk.y; nz[k] = nk.z;
                Vec3 ck = m.albedo0;
                switch (m.kind) {
                    case MatKind::Checker: ck = albedo_at(m, p.prim[k], p.a[k], p.b[k]); [[fallthrough]];
                    case MatKind::Diffuse: diffuse |= 1u << k; break;
                    case MatKind::Mirror: mirror |= 1u << k; break;
                    case MatKind::Glass: glass |= 1u << k; ior_in[k] = m.ior_inside; ior_out[k] = m.ior_outside; break;
                }
                c0[k] = ck.x; c1[k] = ck.y; c2[k] = ck.z;
            }
            n = V3::load(nx, ny, nz);
            c = V3::load(c0, c1, c2);
            n_in = V::load(ior_in);
            n_out = V::load(ior_out);
        } else if constexpr (kRecord) {  // the recorded lane reads the arrays
            h.store(hx, hy, hz);
            n.store(nx, ny, nz);
            c.store(c0, c1, c2);
        }
        const V3 w = V3::load(r.w[0], r.w[1], r.w[2]);
        if (missed) {
            const Vec3& bg = s.settings.background;
            add(missed, w * V3::splat(bg.x, bg.y, bg.z), comp);
        }
        if constexpr (kRecord) {
            if (node >= 0) record_hit(rec->nodes[node], p, hx, hy, hz, nx, ny, nz, c0, c1, c2,
                                      (missed >> rec_lane) & 1u, (diffuse >> rec_lane) & 1u);
        }
        if (!(diffuse | mirror | glass)) return;
        const V cos_d = dot(d, n);
        const Mask front = cos_d < V(0.0);
        if constexpr (kRecord) {
            if (node >= 0 && !((missed >> rec_lane) & 1u)) {
                alignas(64) double cd[kLanes];
                cos_d.store(cd);
                rec->nodes[node].cos = std::fabs(cd[rec_lane]);
                rec->nodes[node].entering = cd[rec_lane] < 0.0;
            }
        }
        const V3 nf = select(front, n, V3{-n.x, -n.y, -n.z});  // faces the incoming ray
        // The spawn offset (geometry.h): relative to the hit point's magnitude and distance.
        const V eps = V(kRelativeOffset) * max(max(max(abs(h.x), abs(h.y)), max(abs(h.z), t)), V(1e-300));
        if (diffuse) {
            const V3 origin = (s.settings.faults & kShadowNoOffset) ? h : h + nf * eps;
            shade_diffuse(depth, diffuse, w, origin, nf, c, comp);
        }
        if ((mirror | glass) && depth < s.settings.max_depth)
            spawn_specular(depth, mirror, glass, w, d, h, nf, cos_d, front, eps, c, n_in, n_out, comp);
        // Otherwise a specular hit at the depth limit is black, as in pbrt's Whitted integrator and Mitsuba's.
        if constexpr (kRecord) {
            if (node >= 0 && (((mirror | glass) >> rec_lane) & 1u) && depth >= s.settings.max_depth)
                rec->nodes[node].status = NodeStatus::DepthLimit;
        }
    }

    // What a node hit (explain): shape, material, point, normal, albedo; the background on a miss.
    void record_hit(NodeRecord& n, const Packet& p, const double* hx, const double* hy, const double* hz,
                    const double* nx, const double* ny, const double* nz, const double* c0, const double* c1,
                    const double* c2, bool missed, bool diffuse) {
        const int k = rec_lane;
        if (missed) {
            const Vec3& bg = s.settings.background;
            n.status = NodeStatus::Missed;
            n.local[0] = bg.x; n.local[1] = bg.y; n.local[2] = bg.z;
            return;
        }
        const Prim& prim = s.bvh.prims[p.prim[k]];
        n.shape = static_cast<int32_t>(prim.shape);
        n.material = s.shape_material[prim.shape];
        n.t = p.tmax[k];
        n.p[0] = hx[k]; n.p[1] = hy[k]; n.p[2] = hz[k];
        n.n[0] = nx[k]; n.n[1] = ny[k]; n.n[2] = nz[k];
        n.albedo[0] = c0[k]; n.albedo[1] = c1[k]; n.albedo[2] = c2[k];
        n.status = diffuse ? NodeStatus::Diffuse : NodeStatus::Specular;
        if (diffuse) {
            const Vec3& amb = s.settings.ambient;
            n.local[0] = c0[k] * amb.x; n.local[1] = c1[k] * amb.y; n.local[2] = c2[k] * amb.z;
        }
    }

    // Radiance goes into its component alone; the sample's value is their sum (trace_camera), so the
    // split costs no more additions than the sample itself, and the components add up to it exactly.
    void add(Mask lanes, const V3& v, int comp) {
        auto& C = acc.C[comp];
        acc.used |= 1u << comp;
        (V::load(C[0]) + select(lanes, v.x, V(0.0))).store(C[0]);
        (V::load(C[1]) + select(lanes, v.y, V(0.0))).store(C[1]);
        (V::load(C[2]) + select(lanes, v.z, V(0.0))).store(C[2]);
    }

    // Ambient, then a shadow packet per light from the points just off the surface (on the side the ray
    // came from).
    void shade_diffuse(int depth, Mask lanes, const V3& w, const V3& origin, const V3& nf, const V3& albedo, int comp) {
        const Vec3& amb = s.settings.ambient;
        const V3 wa = w * albedo;
        add(lanes, ((s.settings.faults & kAmbientNoAlbedo) ? w : wa) * V3::splat(amb.x, amb.y, amb.z), comp);
        Packet& sp = shadow;
        for (size_t li = 0; li < s.lights.size(); ++li) {
            const Light& light = s.lights[li];
            V3 l;
            V dist, falloff;
            if (light.directional) {
                l = V3::splat(-light.pos_or_dir.x, -light.pos_or_dir.y, -light.pos_or_dir.z);
                dist = V(std::numeric_limits<double>::infinity());
                falloff = V(1.0);
            } else {
                const V3 to = V3::splat(light.pos_or_dir.x, light.pos_or_dir.y, light.pos_or_dir.z) - origin;
                const V d2 = dot(to, to);
                const V inv = rsqrt(d2);
                dist = d2 * inv;
                l = to * inv;
                falloff = (s.settings.faults & kFalloffLinear) ? inv : inv * inv;
            }
            const V cos_theta = dot(nf, l);
            sp.active = lanes & (cos_theta > V(0.0));  // else the light is behind this side of the surface
            origin.store(sp.ox, sp.oy, sp.oz);
            l.store(sp.dx, sp.dy, sp.dz);
            (dist * V(1 - 1e-9)).store(sp.tmax);
            const bool rec_here = recording(lanes);
            if (!sp.active) {
                if (rec_here) record_shadow(sp, origin, l, dist, depth, static_cast<int>(li), w, albedo, cos_theta, falloff, false);
                continue;
            }
            sp.finish();
            counts.shadow += popcount(sp.active);
            const Mask blocked = (s.settings.faults & kNoShadows) ? 0u : occluded_packet(s.bvh, sp);
            const V g = V(kInvPi) * cos_theta * falloff;
            if (rec_here)
                record_shadow(sp, origin, l, dist, depth, static_cast<int>(li), w, albedo, cos_theta, falloff,
                              (blocked >> rec_lane) & 1u);
            add(sp.active & ~blocked, wa * V3::splat(light.power.x, light.power.y, light.power.z) * g, comp);
            if (depth == 0)
                for (Mask b = sp.active & blocked; b; b &= b - 1) acc.occluded[__builtin_ctz(b)]++;
        }
    }

    // A shadow ray of the recorded lane (explain): lit (with the light's term), occluded (and by which shape:
    // one closest-hit query, made only here) or behind the surface (no ray traced).
    void record_shadow(const Packet& sp, const V3& origin, const V3& l, const V& dist, int depth, int li, const V3& w,
                       const V3& albedo, const V& cos_theta, const V& falloff, bool blocked) {
        if constexpr (kRecord) {
            const int k = rec_lane;
            alignas(64) double w0[kLanes], w1[kLanes], w2[kLanes], a0[kLanes], a1[kLanes], a2[kLanes], ct[kLanes], fo[kLanes];
            w.store(w0, w1, w2);
            albedo.store(a0, a1, a2);
            cos_theta.store(ct);
            falloff.store(fo);
            const double w3[3] = {w0[k], w1[k], w2[k]};
            // The ray as shaded (the packet's lane is cleared by finish() when this lane is inactive).
            Packet ray{};
            origin.store(ray.ox, ray.oy, ray.oz);
            l.store(ray.dx, ray.dy, ray.dz);
            (dist * V(1 - 1e-9)).store(ray.tmax);
            NodeRecord& n = new_node(NodeKind::Shadow, depth + 1, ray, w3);
            n.parent = rec_at[depth];
            n.light = li;
            n.cos = ct[k];
            n.albedo[0] = a0[k]; n.albedo[1] = a1[k]; n.albedo[2] = a2[k];
            const bool facing = ((sp.active >> k) & 1u) != 0;
            n.status = !facing ? NodeStatus::Behind : (blocked ? NodeStatus::Occluded : NodeStatus::Lit);
            if (n.status == NodeStatus::Lit) {
                const Vec3& pw = s.lights[li].power;
                const double g = kInvPi * ct[k] * fo[k];
                n.local[0] = a0[k] * pw.x * g; n.local[1] = a1[k] * pw.y * g; n.local[2] = a2[k] * pw.z * g;
            }
            if (n.status == NodeStatus::Occluded) {  // which shape, and where
                Packet q = ray;
                q.active = 1u << k;
                q.finish();
                intersect_packet(s.bvh, q);
                if (q.prim[k] >= 0) {
                    n.shape = static_cast<int32_t>(s.bvh.prims[q.prim[k]].shape);
                    n.material = s.shape_material[s.bvh.prims[q.prim[k]].shape];
                    n.t = q.tmax[k];
                    for (int i = 0; i < 3; ++i) n.p[i] = n.o[i] + n.d[i] * n.t;
                }
            }
            (void)sp;
        } else {
            (void)sp; (void)origin; (void)l; (void)dist; (void)depth; (void)li; (void)w; (void)albedo; (void)cos_theta;
            (void)falloff; (void)blocked;
        }
    }

    // The mirror's reflected packet, and for glass the reflected and refracted packets weighted by exact
    // unpolarised Fresnel (entering when the ray meets the front, normal side); then traces them.
    void spawn_specular(int depth, Mask mirror, Mask glass, const V3& w, const V3& d, const V3& h, const V3& nf,
                        V cos_d, Mask front, V eps, const V3& reflectance, V ior_in, V ior_out, int comp) {
        Rays& R = children[depth][0];
        Rays& T = children[depth][1];
        V3 rd = d - nf * (V(2.0) * dot(d, nf));
        if (s.settings.faults & kReflectionTilt) rd = rd + V3::splat(0.0, 0.05, 0.0);
        const V rinv = rsqrt(dot(rd, rd));
        (h + nf * eps).store(R.p.ox, R.p.oy, R.p.oz);
        (rd * rinv).store(R.p.dx, R.p.dy, R.p.dz);
        V(std::numeric_limits<double>::infinity()).store(R.p.tmax);
        Mask reflect = mirror, refract = 0;
        V F(1.0);
        if (glass) {
            const V n1 = select(front, ior_out, ior_in), n2 = select(front, ior_in, ior_out);
            const V eta = n1 / n2;
            const V cos_i = min(V(1.0), abs(cos_d));
            const V sin2_t = eta * eta * max(V(0.0), V(1.0) - cos_i * cos_i);
            const Mask transmits = sin2_t < V(1.0);  // else total internal reflection
            const V cos_t = sqrt(max(V(0.0), V(1.0) - sin2_t));
            const V cos_f = (s.settings.faults & kFresnelCosI) ? cos_i : cos_t;
            const V rs = (n1 * cos_i - n2 * cos_f) / (n1 * cos_i + n2 * cos_f);
            const V rp = (n2 * cos_i - n1 * cos_f) / (n2 * cos_i + n1 * cos_f);
            F = select(transmits, V(0.5) * (rs * rs + rp * rp), V(1.0));
            if (s.settings.faults & kConstantFresnel) F = select(transmits, V(0.1), V(1.0));
            reflect |= glass & (F > V(0.0));
            refract = glass & (F < V(1.0));
            // Snell's law; radiance is compressed by (n1 / n2)^2 crossing into the denser side, as Mitsuba
            // transports it.
            V3 td = d * eta + nf * (eta * cos_i - cos_t);
            if (s.settings.faults & kSnellInverted) {  // n2 / n1 in Snell's law alone; F and the weights stay
                const V eta_x = n2 / n1;
                const V cos_x = sqrt(max(V(0.0), V(1.0) - eta_x * eta_x * max(V(0.0), V(1.0) - cos_i * cos_i)));
                td = d * eta_x + nf * (eta_x * cos_i - cos_x);
            }
            const V tinv = rsqrt(dot(td, td));
            (h - nf * eps).store(T.p.ox, T.p.oy, T.p.oz);
            (td * tinv).store(T.p.dx, T.p.dy, T.p.dz);
            V(std::numeric_limits<double>::infinity()).store(T.p.tmax);
            (w * ((V(1.0) - F) * eta * eta)).store(T.w[0], T.w[1], T.w[2]);
        }
        const V3 rw = select(glass, w * F, w * ((s.settings.faults & kMirrorSquared) ? reflectance * reflectance : reflectance));
        rw.store(R.w[0], R.w[1], R.w[2]);
        const Mask refract0 = refract, reflect0 = reflect;
        // The tree's bounds (geometry.h): too light a branch is not traced, nor one past the budget.
        reflect &= max(max(rw.x, rw.y), rw.z) >= V(kMinWeight);
        if (refract) refract &= max(max(V::load(T.w[0]), V::load(T.w[1])), V::load(T.w[2])) >= V(kMinWeight);
        const Mask reflect1 = reflect, refract1 = refract;
        // Per lane, the reflected ray first: a ray past the budget is dropped (and the first one counted).
        for (Mask* child : {&reflect, &refract}) {
#if WT_AVX512
            static_assert(kLanes == 16, "one register of 16 counters");
            const __mmask16 c = static_cast<__mmask16>(*child);
            const __m512i spent = _mm512_loadu_si512(acc.spent), cap = _mm512_set1_epi32(kMaxSpecularRays);
            *child &= ~static_cast<Mask>(_mm512_mask_cmpge_epi32_mask(c, spent, cap));
            counts.truncated += popcount(_mm512_mask_cmpeq_epi32_mask(c, spent, cap));
            _mm512_storeu_si512(acc.spent, _mm512_mask_add_epi32(spent, c, spent, _mm512_set1_epi32(1)));
#else
            for (Mask lanes = *child; lanes; lanes &= lanes - 1) {
                const int k = __builtin_ctz(lanes);
                if (acc.spent[k] >= kMaxSpecularRays) *child &= ~(1u << k);
                if (acc.spent[k]++ == kMaxSpecularRays) counts.truncated++;
            }
#endif
        }
        R.p.active = reflect;
        T.p.active = refract;
        acc.reflection |= reflect;
        acc.refraction |= refract;
        counts.reflection += popcount(reflect);
        counts.refraction += popcount(refract);
        if constexpr (kRecord) {
            if (recording(mirror | glass) && rec_at[depth] >= 0) {
                const int k = rec_lane;
                NodeRecord& n = rec->nodes[rec_at[depth]];
                const bool is_glass = (glass >> k) & 1u;
                alignas(64) double f[kLanes], e0[kLanes], e1[kLanes], rf[3][kLanes];
                F.store(f);
                reflectance.store(rf[0], rf[1], rf[2]);
                select(front, ior_out, ior_in).store(e0);
                select(front, ior_in, ior_out).store(e1);
                n.F = is_glass ? f[k] : 0.0;
                n.eta = is_glass ? e0[k] / e1[k] : 0.0;
                auto& fr = rec_factor[depth];
                for (int ch = 0; ch < 3; ++ch) {
                    fr[0][ch] = is_glass ? f[k] : rf[ch][k];
                    fr[1][ch] = is_glass ? (1.0 - f[k]) * (e0[k] / e1[k]) * (e0[k] / e1[k]) : 0.0;
                }
                auto why = [&](Mask before, Mask weighted, Mask final_) {
                    if (!((before >> k) & 1u)) return is_glass ? Skip::TotalInternal : Skip::NotApplicable;
                    if (!((weighted >> k) & 1u)) return Skip::LowWeight;
                    if (!((final_ >> k) & 1u)) return Skip::Budget;
                    return Skip::None;
                };
                n.no_reflect = why(reflect0, reflect1, reflect);
                n.no_refract = is_glass ? why(refract0, refract1, refract) : Skip::NotApplicable;
                if (is_glass && !((reflect0 >> k) & 1u)) n.no_reflect = Skip::NotApplicable;  // F == 0
            }
        }
        // The first specular event decides the component: below the camera ray's own hit, the reflected
        // packet carries "via reflection" and the refracted one "via refraction"; deeper, they inherit.
        if (reflect) trace(R, depth + 1, depth == 0 ? kViaReflection : comp, NodeKind::Reflected);
        if (refract) trace(T, depth + 1, depth == 0 ? kViaRefraction : comp, NodeKind::Refracted);
    }

    // Traces the camera rays through raster points (px, py) of lanes 0 .. n - 1; the results are in acc.
    void trace_camera(const double* px, const double* py, int n) {
        Rays& cam = camera;
        camera_rays(s.camera, px, py, cam.p);
        V3::splat(1, 1, 1).store(cam.w[0], cam.w[1], cam.w[2]);
        for (unsigned q = acc.used; q; q &= q - 1) {  // the last packet's components back to zero
            auto& comp = acc.C[__builtin_ctz(q)];
            V3::splat(0, 0, 0).store(comp[0], comp[1], comp[2]);
        }
        acc.used = 0;
        V(0.0).store(acc.occluded);
        for (int l = 0; l < kLanes; ++l) acc.shape[l] = acc.material[l] = -1, acc.spent[l] = 0;
        acc.reflection = acc.refraction = 0;
        cam.p.active = n >= kLanes ? (kLanes >= 32 ? ~0u : (1u << kLanes) - 1) : (1u << n) - 1;
        counts.camera += n;
        if constexpr (kRecord) {
            if (recording(cam.p.active)) {
                rec->px = px[rec_lane];
                rec->py = py[rec_lane];
            }
        }
        trace(cam, 0, kDirect, NodeKind::Camera);
        // The sample's value: the sum of the components it has, direct first (a tree without specular
        // hits: the direct component itself).
        V3 L = V3::splat(0, 0, 0);
        for (unsigned q = acc.used, first = 1; q; q &= q - 1, first = 0) {
            const auto& comp = acc.C[__builtin_ctz(q)];
            const V3 c = V3::load(comp[0], comp[1], comp[2]);
            L = first ? c : L + c;
        }
        // Never let a NaN or Inf reach the image (nor its components).
        const Mask finite = isfinite(L.x) & isfinite(L.y) & isfinite(L.z);
        const Mask bad = cam.p.active & ~finite;
        if (bad) {
            counts.nonfinite += popcount(bad);
            for (unsigned q = acc.used; q; q &= q - 1) {
                auto& comp = acc.C[__builtin_ctz(q)];
                select(finite, V3::load(comp[0], comp[1], comp[2]), V3::splat(0, 0, 0)).store(comp[0], comp[1], comp[2]);
            }
        }
        select(finite, L, V3::splat(0, 0, 0)).store(acc.L[0], acc.L[1], acc.L[2]);
        if constexpr (kRecord) {
            if (recording(cam.p.active)) finish_recording();
        }
    }

    // The recorded sample's value, and every node's radiance from the leaves up (children follow their
    // parent in pre-order, so one reverse pass sees every child before its parent).
    void finish_recording() {
        for (int ch = 0; ch < 3; ++ch) rec->value[ch] = acc.L[ch][rec_lane];
        auto& nodes = rec->nodes;
        for (auto& n : nodes)
            for (int ch = 0; ch < 3; ++ch) n.radiance[ch] = n.local[ch];
        for (size_t i = nodes.size(); i-- > 1;) {
            const NodeRecord& n = nodes[i];
            for (int ch = 0; ch < 3; ++ch) nodes[n.parent].radiance[ch] += n.factor[ch] * n.radiance[ch];
        }
    }

    // Chooses the lane to record in a packet of samples (explain only): the lane holding the wanted sample.
    void pick_lane(int x, int y, const int* lane_sample, int n) {
        if constexpr (kRecord) {
            rec_lane = -1;
            if (x != rec->x || y != rec->y) return;
            for (int l = 0; l < n; ++l)
                if (lane_sample[l] == rec->sample) rec_lane = l;
        } else {
            (void)x; (void)y; (void)lane_sample; (void)n;
        }
    }
};

}  // namespace
}  // namespace wt
