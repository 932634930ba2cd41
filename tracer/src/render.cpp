// The Whitted ray tree, traced a packet at a time.
//
// A packet holds kLanes camera samples of one tile (neighbouring sub-pixel points, so its rays are
// coherent). The packet is intersected, shaded lane by lane in vector loops, and its children are packets
// too: one shadow packet per light, one packet of reflected and one of refracted rays. Lane k of every
// packet in the tree belongs to the same camera sample, so radiance is summed straight into that sample's
// lane: no queues, no scatter. Lanes that do not take a branch are masked off (their packet may be
// sparse, which costs less than gathering rays into new packets). The sum, the depth rule and the order
// of work inside a tile are fixed: bit-identical images for any thread count.
#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <thread>
#include <type_traits>

#include "packet.h"
#include "scene.h"
#include "simd.h"

namespace wt {
namespace {

constexpr double kInvPi = 0.31830988618379067154;
constexpr int kTile = 16;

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

// A packet of rays with the weight each carries: the product of the specular weights from the camera.
struct alignas(64) Rays {
    Packet p;
    double w[3][kLanes];
};

// What the tree adds up for the kLanes camera samples of one packet.
struct alignas(64) Samples {
    double L[3][kLanes];
    double occluded[kLanes];   // lights occluded at the camera ray's own (diffuse) hit
    int32_t shape[kLanes], material[kLanes];  // first hit, -1 for a miss
    int32_t spent[kLanes];                     // reflected and refracted rays this sample has spawned
    unsigned reflection, refraction;           // lanes to which a reflected / refracted ray contributed
};

inline int popcount(unsigned m) { return __builtin_popcount(m); }

struct TileTracer {
    const SceneData& s;
    RayCounts counts;
    std::vector<std::array<Rays, 2>> children;  // per depth: the reflected and the refracted packet
    Rays camera;
    Packet shadow;
    Samples acc;

    explicit TileTracer(const SceneData& scene)
        : s(scene), children(static_cast<size_t>(std::max(0, scene.settings.max_depth)) + 1) {}

    Vec3 albedo_at(const Material& m, int32_t prim, double a, double b) const {
        if (m.kind != MatKind::Checker) return m.albedo0;
        const Rect& r = s.bvh.rects[s.bvh.prims[prim].index];
        // Squares are counted from the rectangle's (-u, -v) corner; that corner's square has albedo0. The
        // parity is taken in double: a tiny square makes indices far beyond any integer type.
        const double i = std::floor((a + r.hu) / m.square), j = std::floor((b + r.hv) / m.square);
        return std::fmod(std::fabs(i) + std::fabs(j), 2.0) == 1.0 ? m.albedo1 : m.albedo0;
    }

    // Shades one packet at the given depth: background for misses, ambient and one shadow packet per light
    // for diffuse hits, and the reflected and refracted packets (traced recursively) for specular hits.
    void trace(Rays& r, int depth) {
        Packet& p = r.p;
        p.finish();
        intersect_packet(s.bvh, p);
        // Per-lane lookups (primitive, material, normal) are a gather; the arithmetic after it is done on all
        // lanes at once, and each result is kept only for the lanes it belongs to.
        const V3 o = V3::load(p.ox, p.oy, p.oz), d = V3::load(p.dx, p.dy, p.dz);
        const V t = V::load(p.tmax);
        const V3 h = o + d * t;  // hit points
        alignas(64) double hx[kLanes], hy[kLanes], hz[kLanes];
        h.store(hx, hy, hz);
        alignas(64) double nx[kLanes], ny[kLanes], nz[kLanes], c0[kLanes], c1[kLanes], c2[kLanes];
        alignas(64) double ior_in[kLanes], ior_out[kLanes];
        Mask diffuse = 0, mirror = 0, glass = 0, missed = 0;
        // Every lane on one flat primitive, not a checker (most packets on meshes and walls): one lookup.
        const int32_t first = p.active ? p.prim[__builtin_ctz(p.active)] : -1;
        Mask gather = p.active;
        if (first >= 0 && (lanes_equal(p.prim, first) & p.active) == p.active) {
            const Prim& prim = s.bvh.prims[first];
            const Material& m = s.materials[s.shape_material[prim.shape]];
            if (prim.kind != PrimKind::Sphere && m.kind != MatKind::Checker) {
                const Vec3 n = prim.kind == PrimKind::Rect ? s.bvh.rects[prim.index].n : s.bvh.triangle_normals[prim.index];
                V3::splat(n.x, n.y, n.z).store(nx, ny, nz);
                V3::splat(m.albedo0.x, m.albedo0.y, m.albedo0.z).store(c0, c1, c2);
                const bool is_glass = m.kind == MatKind::Glass;
                V(is_glass ? m.ior_inside : 1.0).store(ior_in);
                V(is_glass ? m.ior_outside : 1.0).store(ior_out);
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
        if (gather) {  // misses and inactive lanes keep harmless values
            for (int k = 0; k < kLanes; ++k) {
                nx[k] = ny[k] = 0; nz[k] = 1; c0[k] = c1[k] = c2[k] = 0; ior_in[k] = ior_out[k] = 1;
            }
        }
        for (Mask lanes = gather; lanes; lanes &= lanes - 1) {
            const int k = __builtin_ctz(lanes);
            if (p.prim[k] < 0) { missed |= 1u << k; continue; }
            const Prim& prim = s.bvh.prims[p.prim[k]];
            const Material& m = s.materials[s.shape_material[prim.shape]];
            if (depth == 0) {
                acc.shape[k] = static_cast<int32_t>(prim.shape);
                acc.material[k] = static_cast<int32_t>(m.kind);
            }
            Vec3 n;
            switch (prim.kind) {
                case PrimKind::Sphere: n = normalize(Vec3{hx[k], hy[k], hz[k]} - s.bvh.spheres[prim.index].c); break;
                case PrimKind::Rect: n = s.bvh.rects[prim.index].n; break;
                default: n = s.bvh.triangle_normals[prim.index]; break;
            }
            nx[k] = n.x; ny[k] = n.y; nz[k] = n.z;
            Vec3 c = m.albedo0;
            switch (m.kind) {
                case MatKind::Checker: c = albedo_at(m, p.prim[k], p.a[k], p.b[k]); [[fallthrough]];
                case MatKind::Diffuse: diffuse |= 1u << k; break;
                case MatKind::Mirror: mirror |= 1u << k; break;
                case MatKind::Glass: glass |= 1u << k; ior_in[k] = m.ior_inside; ior_out[k] = m.ior_outside; break;
            }
            c0[k] = c.x; c1[k] = c.y; c2[k] = c.z;
        }
        const V3 w = V3::load(r.w[0], r.w[1], r.w[2]);
        if (missed) {
            const Vec3& bg = s.settings.background;
            add(missed, w * V3::splat(bg.x, bg.y, bg.z));
        }
        if (!(diffuse | mirror | glass)) return;
        const V3 n = V3::load(nx, ny, nz);
        const V cos_d = dot(d, n);
        const Mask front = cos_d < V(0.0);
        const V3 nf = select(front, n, V3{-n.x, -n.y, -n.z});  // faces the incoming ray
        // The spawn offset (geometry.h): relative to the hit point's magnitude and distance.
        const V eps = V(kRelativeOffset) * max(max(max(abs(h.x), abs(h.y)), max(abs(h.z), t)), V(1e-300));
        const V3 c = V3::load(c0, c1, c2);
        if (diffuse) shade_diffuse(depth, diffuse, w, h + nf * eps, nf, c);
        if ((mirror | glass) && depth < s.settings.max_depth)
            spawn_specular(depth, mirror, glass, w, d, h, nf, cos_d, front, eps, c, V::load(ior_in), V::load(ior_out));
        // Otherwise a specular hit at the depth limit is black, as in pbrt's Whitted integrator and Mitsuba's.
    }

    void add(Mask lanes, const V3& v) {
        (V::load(acc.L[0]) + select(lanes, v.x, V(0.0))).store(acc.L[0]);
        (V::load(acc.L[1]) + select(lanes, v.y, V(0.0))).store(acc.L[1]);
        (V::load(acc.L[2]) + select(lanes, v.z, V(0.0))).store(acc.L[2]);
    }

    // Ambient, then a shadow packet per light from the points just off the surface (on the side the ray
    // came from).
    void shade_diffuse(int depth, Mask lanes, const V3& w, const V3& origin, const V3& nf, const V3& albedo) {
        const Vec3& amb = s.settings.ambient;
        const V3 wa = w * albedo;
        add(lanes, wa * V3::splat(amb.x, amb.y, amb.z));
        Packet& sp = shadow;
        for (const Light& light : s.lights) {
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
                falloff = inv * inv;
            }
            const V cos_theta = dot(nf, l);
            sp.active = lanes & (cos_theta > V(0.0));  // else the light is behind this side of the surface
            if (!sp.active) continue;
            origin.store(sp.ox, sp.oy, sp.oz);
            l.store(sp.dx, sp.dy, sp.dz);
            (dist * V(1 - 1e-9)).store(sp.tmax);
            sp.finish();
            counts.shadow += popcount(sp.active);
            const Mask blocked = (s.settings.faults & kNoShadows) ? 0u : occluded_packet(s.bvh, sp);
            const V g = V(kInvPi) * cos_theta * falloff;
            add(sp.active & ~blocked, wa * V3::splat(light.power.x, light.power.y, light.power.z) * g);
            if (depth == 0)
                for (Mask b = sp.active & blocked; b; b &= b - 1) acc.occluded[__builtin_ctz(b)]++;
        }
    }

    // The mirror's reflected packet, and for glass the reflected and refracted packets weighted by exact
    // unpolarised Fresnel (entering when the ray meets the front, normal side); then traces them.
    void spawn_specular(int depth, Mask mirror, Mask glass, const V3& w, const V3& d, const V3& h, const V3& nf,
                        V cos_d, Mask front, V eps, const V3& reflectance, V ior_in, V ior_out) {
        Rays& R = children[depth][0];
        Rays& T = children[depth][1];
        const V3 rd = d - nf * (V(2.0) * dot(d, nf));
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
            const V rs = (n1 * cos_i - n2 * cos_t) / (n1 * cos_i + n2 * cos_t);
            const V rp = (n2 * cos_i - n1 * cos_t) / (n2 * cos_i + n1 * cos_t);
            F = select(transmits, V(0.5) * (rs * rs + rp * rp), V(1.0));
            if (s.settings.faults & kConstantFresnel) F = select(transmits, V(0.1), V(1.0));
            reflect |= glass & (F > V(0.0));
            refract = glass & (F < V(1.0));
            // Snell's law; radiance is compressed by (n1 / n2)^2 crossing into the denser side, as Mitsuba
            // transports it.
            const V3 td = d * eta + nf * (eta * cos_i - cos_t);
            const V tinv = rsqrt(dot(td, td));
            (h - nf * eps).store(T.p.ox, T.p.oy, T.p.oz);
            (td * tinv).store(T.p.dx, T.p.dy, T.p.dz);
            V(std::numeric_limits<double>::infinity()).store(T.p.tmax);
            (w * ((V(1.0) - F) * eta * eta)).store(T.w[0], T.w[1], T.w[2]);
        }
        const V3 rw = select(glass, w * F, w * reflectance);
        rw.store(R.w[0], R.w[1], R.w[2]);
        // The tree's bounds (geometry.h): too light a branch is not traced, nor one past the budget.
        reflect &= max(max(rw.x, rw.y), rw.z) >= V(kMinWeight);
        if (refract) refract &= max(max(V::load(T.w[0]), V::load(T.w[1])), V::load(T.w[2])) >= V(kMinWeight);
        for (Mask lanes = reflect | refract; lanes; lanes &= lanes - 1) {
            const int k = __builtin_ctz(lanes);
            for (Mask* child : {&reflect, &refract}) {
                if (!((*child >> k) & 1u)) continue;
                if (acc.spent[k] >= kMaxSpecularRays) {
                    *child &= ~(1u << k);
                    if (acc.spent[k]++ == kMaxSpecularRays) counts.truncated++;
                } else {
                    acc.spent[k]++;
                }
            }
        }
        R.p.active = reflect;
        T.p.active = refract;
        acc.reflection |= reflect;
        acc.refraction |= refract;
        counts.reflection += popcount(reflect);
        counts.refraction += popcount(refract);
        if (reflect) trace(R, depth + 1);
        if (refract) trace(T, depth + 1);
    }

    struct PixelSums {
        double sum[3] = {0, 0, 0}, sum2[3] = {0, 0, 0}, refl = 0, refr = 0, occ = 0;
    };
    std::vector<PixelSums> sums;
    std::vector<uint64_t> keys;  // per pixel of the tile: its generator's seed
    std::vector<int> order;      // the tile's pixels in the order their samples are traced
    std::vector<double> strata_x, strata_y;  // per sample index: its stratum's corner (or centre)

    // Traces the camera rays through raster points (px, py) of lanes 0 .. n - 1; the results are in acc.
    void trace_camera(const double* px, const double* py, int n) {
        const Camera& c = s.camera;
        Rays& cam = camera;
        const double ax = 2.0 / c.width * c.tan_x, ay = 2.0 / c.height * c.tan_y;
        const V sx = V::load(px) * V(ax) - V(c.tan_x);
        const V sy = V(c.tan_y) - V::load(py) * V(ay);
        const V3 dir = V3::splat(c.forward.x, c.forward.y, c.forward.z) +
                       V3::splat(c.right.x, c.right.y, c.right.z) * sx + V3::splat(c.up.x, c.up.y, c.up.z) * sy;
        (dir * rsqrt(dot(dir, dir))).store(cam.p.dx, cam.p.dy, cam.p.dz);
        V3::splat(c.eye.x, c.eye.y, c.eye.z).store(cam.p.ox, cam.p.oy, cam.p.oz);
        V(std::numeric_limits<double>::infinity()).store(cam.p.tmax);
        V3::splat(1, 1, 1).store(cam.w[0], cam.w[1], cam.w[2]);
        V3::splat(0, 0, 0).store(acc.L[0], acc.L[1], acc.L[2]);
        V(0.0).store(acc.occluded);
        for (int l = 0; l < kLanes; ++l) acc.shape[l] = acc.material[l] = -1, acc.spent[l] = 0;
        acc.reflection = acc.refraction = 0;
        cam.p.active = n >= kLanes ? (kLanes >= 32 ? ~0u : (1u << kLanes) - 1) : (1u << n) - 1;
        counts.camera += n;
        trace(cam, 0);
        // Never let a NaN or Inf reach the image.
        const V3 L = V3::load(acc.L[0], acc.L[1], acc.L[2]);
        const Mask finite = isfinite(L.x) & isfinite(L.y) & isfinite(L.z);
        counts.nonfinite += popcount(cam.p.active & ~finite);
        select(finite, L, V3::splat(0, 0, 0)).store(acc.L[0], acc.L[1], acc.L[2]);
    }

    void render_tile(int x0, int y0, int x1, int y1, const Outputs& out) {
        const Settings& st = s.settings;
        const Camera& c = s.camera;
        const int tw = x1 - x0, th = y1 - y0, npix = tw * th, spp = st.spp;
        const int k = static_cast<int>(std::lround(std::sqrt(static_cast<double>(spp))));
        const bool square = k * k == spp;
        sums.assign(npix, PixelSums{});
        keys.resize(npix);
        for (int j = 0; j < npix; ++j) {
            const uint64_t pix = static_cast<uint64_t>(y0 + j / tw) * c.width + (x0 + j % tw);
            keys[j] = mix64(st.seed ^ mix64((st.faults & kSharedSequence) ? 0 : pix));
        }
        // Samples in pixel-major order, kLanes at a time: a packet is the samples of one pixel (or of a few
        // neighbouring ones at low spp), which are as coherent as rays get. Each pixel's generator runs
        // through its samples in order.
        const int64_t total = static_cast<int64_t>(npix) * spp;
        // Each sample's offset in the pixel before jitter, in units of a stratum: centres are Mitsuba's
        // unjittered stratified points; jittered samples add a uniform point in [0, 1)^2 of the stratum, or
        // of the whole pixel when spp is not a square.
        const bool strata = !st.jittered || square;
        const V strata_side(strata ? static_cast<double>(k) : 1.0);
        strata_x.resize(spp);
        strata_y.resize(spp);
        for (int i = 0; i < spp; ++i) {
            const double centre = st.jittered ? 0.0 : 0.5;
            strata_x[i] = strata ? i % k + centre : 0.0;
            strata_y[i] = strata ? i / k + centre : 0.0;
        }
        if (spp % kLanes == 0) {  // whole packets per pixel: sums stay in vectors until the pixel is done
            alignas(64) double px[kLanes], py[kLanes], u[kLanes], v[kLanes];
            alignas(64) uint64_t z[kLanes];
            for (int j = 0; j < npix; ++j) {
                const double x = x0 + j % tw, y = y0 + j / tw;
                V3 sum = V3::splat(0, 0, 0), sum2 = sum;
                V occ(0.0);
                int refl = 0, refr = 0;
                for (int i0 = 0; i0 < spp; i0 += kLanes) {
                    V fx = V::loadu(&strata_x[i0]), fy = V::loadu(&strata_y[i0]);
                    if (st.jittered) {
                        // Sample i uses outputs 2i and 2i + 1 of the pixel's generator.
                        const uint64_t z0 = keys[j] + (2 * static_cast<uint64_t>(i0) + 1) * kGamma;
                        for (int l = 0; l < kLanes; ++l) z[l] = z0 + static_cast<uint64_t>(2 * l) * kGamma;
                        uniforms(z, u, v);
                        if (st.faults) plant_sampler_faults(st.faults, u, v);
                        fx = fx + V::load(u);
                        fy = fy + V::load(v);
                    }
                    (V(x) + fx / strata_side).store(px);
                    (V(y) + fy / strata_side).store(py);
                    if (out.points) {  // the very points traced below
                        const size_t base = (static_cast<size_t>(y) * c.width + static_cast<size_t>(x)) * spp + i0;
                        for (int l = 0; l < kLanes; ++l) {
                            out.points[2 * (base + l)] = px[l];
                            out.points[2 * (base + l) + 1] = py[l];
                        }
                    }
                    trace_camera(px, py, kLanes);
                    const V3 L = V3::load(acc.L[0], acc.L[1], acc.L[2]);
                    sum = sum + L;
                    sum2 = sum2 + L * L;
                    occ = occ + V::load(acc.occluded);
                    refl += popcount(acc.reflection);
                    refr += popcount(acc.refraction);
                    if (i0 == 0) {  // a pixel's AOVs are its first sample's
                        const size_t pix = static_cast<size_t>(y) * c.width + static_cast<size_t>(x);
                        out.shape_id[pix] = acc.shape[0];
                        out.material[pix] = acc.material[0];
                    }
                }
                PixelSums& ps = sums[j];
                ps.sum[0] = reduce_add(sum.x); ps.sum[1] = reduce_add(sum.y); ps.sum[2] = reduce_add(sum.z);
                ps.sum2[0] = reduce_add(sum2.x); ps.sum2[1] = reduce_add(sum2.y); ps.sum2[2] = reduce_add(sum2.z);
                ps.refl = refl;
                ps.refr = refr;
                ps.occ = reduce_add(occ);
            }
            write_tile(x0, y0, tw, npix, out);
            return;
        }
        // Pixels in blocks of about kLanes / spp (4 x 4 at spp 1, 2 x 2 at spp 4), row by row inside a block:
        // a packet then covers a square patch rather than a strip of a row, and its rays part ways later.
        // Each pixel's samples stay consecutive and in order, so the sums are those of any other order.
        const int per = std::max(1, kLanes / spp);
        const int bw = per >= 16 ? 4 : (per >= 4 ? 2 : per), bh = per >= 16 ? 4 : (per >= 8 ? 4 : (per >= 4 ? 2 : 1));
        order.clear();
        for (int by = 0; by < th; by += bh)
            for (int bx = 0; bx < tw; bx += bw)
                for (int y = by; y < std::min(th, by + bh); ++y)
                    for (int x = bx; x < std::min(tw, bx + bw); ++x) order.push_back(y * tw + x);
        int jo = 0, j = order[0], i = 0;  // the next lane's pixel (order[jo] = j in the tile) and sample
        alignas(64) double px[kLanes], py[kLanes], fx[kLanes], fy[kLanes], u[kLanes], v[kLanes];
        alignas(64) uint64_t z[kLanes];
        int lane_pixel[kLanes], lane_sample[kLanes];
        for (int64_t q0 = 0; q0 < total; q0 += kLanes) {
            const int n = static_cast<int>(std::min<int64_t>(kLanes, total - q0));
            for (int l = 0; l < n; ++l) {
                fx[l] = strata_x[i];
                fy[l] = strata_y[i];
                px[l] = x0 + j % tw;
                py[l] = y0 + j / tw;
                z[l] = keys[j] + (2 * static_cast<uint64_t>(i) + 1) * kGamma;
                lane_pixel[l] = j;
                lane_sample[l] = i;
                if (++i == spp) {
                    i = 0;
                    if (++jo < npix) j = order[jo];
                }
            }
            for (int l = n; l < kLanes; ++l) {
                px[l] = px[0]; py[l] = py[0]; fx[l] = fx[0]; fy[l] = fy[0]; z[l] = z[0];
            }
            if (st.jittered) {
                uniforms(z, u, v);
                if (st.faults) plant_sampler_faults(st.faults, u, v);
                (V::load(fx) + V::load(u)).store(fx);
                (V::load(fy) + V::load(v)).store(fy);
            }
            (V::load(px) + V::load(fx) / strata_side).store(px);
            (V::load(py) + V::load(fy) / strata_side).store(py);
            if (out.points) {  // the very points traced below
                for (int l = 0; l < n; ++l) {
                    const int jj = lane_pixel[l];
                    const size_t pix = static_cast<size_t>(y0 + jj / tw) * c.width + (x0 + jj % tw);
                    out.points[2 * (pix * spp + lane_sample[l])] = px[l];
                    out.points[2 * (pix * spp + lane_sample[l]) + 1] = py[l];
                }
            }
            trace_camera(px, py, n);
            for (int l = 0; l < n; ++l) {  // into the pixels' sums
                const double L[3] = {acc.L[0][l], acc.L[1][l], acc.L[2][l]};
                PixelSums& ps = sums[lane_pixel[l]];
                for (int ch = 0; ch < 3; ++ch) { ps.sum[ch] += L[ch]; ps.sum2[ch] += L[ch] * L[ch]; }
                ps.refl += (acc.reflection >> l) & 1u;
                ps.refr += (acc.refraction >> l) & 1u;
                ps.occ += acc.occluded[l];
            }
            for (int l = 0; l < n; ++l) {
                if (lane_sample[l] != 0) continue;  // a pixel's AOVs are its first sample's
                const int jj = lane_pixel[l];
                const size_t pix = static_cast<size_t>(y0 + jj / tw) * c.width + (x0 + jj % tw);
                out.shape_id[pix] = acc.shape[l];
                out.material[pix] = acc.material[l];
            }
        }
        write_tile(x0, y0, tw, npix, out);
    }

    // Each pixel's mean, the variance of the mean, and the AOV fractions, from the sums.
    void write_tile(int x0, int y0, int tw, int npix, const Outputs& out) {
        const Camera& c = s.camera;
        const int spp = s.settings.spp;
        for (int jj = 0; jj < npix; ++jj) {
            const size_t pix = static_cast<size_t>(y0 + jj / tw) * c.width + (x0 + jj % tw);
            const PixelSums& ps = sums[jj];
            const double n = spp;
            bool overflow = false;
            for (int ch = 0; ch < 3; ++ch) {
                double mean = ps.sum[ch] / n;
                double var = n > 1 ? std::max(0.0, (ps.sum2[ch] - n * mean * mean) / (n - 1)) / n : 0.0;
                out.image[3 * pix + ch] = static_cast<float>(mean);
                out.variance[3 * pix + ch] = static_cast<float>(var);
                // Finite doubles can still be beyond float32 (or their squares beyond double): counted,
                // and refused by tracer.render, never passed on silently as Inf.
                overflow |= !std::isfinite(out.image[3 * pix + ch]) || !std::isfinite(out.variance[3 * pix + ch]);
            }
            counts.overflowed += overflow;
            out.reflection[pix] = static_cast<float>(ps.refl / n);
            out.refraction[pix] = static_cast<float>(ps.refr / n);
            out.occluded[pix] = static_cast<float>(ps.occ / n);
        }
    }
};

}  // namespace

bool render(const SceneData& scene, const Outputs& out, Control& control, RayCounts& counts) {
    const int w = scene.camera.width, h = scene.camera.height;
    const int tiles_x = (w + kTile - 1) / kTile, tiles_y = (h + kTile - 1) / kTile;
    const int n_tiles = tiles_x * tiles_y;
    std::atomic<int> next{0};
    std::vector<RayCounts> per_thread(std::max(1, std::min(scene.settings.threads, n_tiles)));
    auto work = [&](int t) {
        TileTracer tracer(scene);
        for (int tile; (tile = next.fetch_add(1)) < n_tiles;) {
            if (control.cancel.load(std::memory_order_relaxed)) break;
            const int tx = tile % tiles_x, ty = tile / tiles_x;
            const int x0 = tx * kTile, y0 = ty * kTile;
            const int x1 = std::min(w, x0 + kTile), y1 = std::min(h, y0 + kTile);
            tracer.render_tile(x0, y0, x1, y1, out);
            control.pixels_done.fetch_add(static_cast<int64_t>(y1 - y0) * (x1 - x0), std::memory_order_relaxed);
        }
        per_thread[t] = tracer.counts;
    };
    const int n_threads = static_cast<int>(per_thread.size());
    std::vector<std::thread> pool;
    for (int t = 1; t < n_threads; ++t) pool.emplace_back(work, t);
    work(0);
    for (auto& th : pool) th.join();
    for (const auto& c : per_thread) counts.add(c);
    return !control.cancel.load();
}

}  // namespace wt
