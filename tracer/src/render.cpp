// The Whitted ray tree: one recursive trace(ray, depth) as in the lecture, plus pixel sampling and threads.
#include <algorithm>
#include <cmath>
#include <thread>

#include "scene.h"

namespace wt {
namespace {

constexpr double kInvPi = 0.31830988618379067154;
constexpr int kTile = 16;

// PCG32 (O'Neill), seeded per pixel so that every pixel's samples are independent of thread scheduling.
struct Pcg32 {
    uint64_t state, inc;
    Pcg32(uint64_t seed, uint64_t stream) : state(0), inc((stream << 1u) | 1u) {
        next(); state += seed; next();
    }
    uint32_t next() {
        uint64_t old = state;
        state = old * 6364136223846793005ULL + inc;
        uint32_t xs = static_cast<uint32_t>(((old >> 18u) ^ old) >> 27u);
        uint32_t rot = static_cast<uint32_t>(old >> 59u);
        return (xs >> rot) | (xs << ((-rot) & 31));
    }
    double uniform() { return next() * (1.0 / 4294967296.0); }  // [0, 1)
};

inline uint64_t mix64(uint64_t x) {  // splitmix64 finaliser
    x += 0x9E3779B97F4A7C15ULL;
    x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ULL;
    x = (x ^ (x >> 27)) * 0x94D049BB133111EBULL;
    return x ^ (x >> 31);
}

struct SampleInfo {
    bool reflection = false, refraction = false;
    int occluded = 0;
    int32_t shape = -1, material = -1;
};

struct Tracer {
    const SceneData& s;
    RayCounts counts;

    Vec3 albedo_at(const Material& m, const Hit& h) const {
        if (m.kind != MatKind::Checker) return m.albedo0;
        const Rect& r = s.bvh.rects[s.bvh.prims[h.prim].index];
        // Squares are counted from the rectangle's (-u, -v) corner; that corner's square has albedo0.
        long long i = static_cast<long long>(std::floor((h.a + r.hu) / m.square));
        long long j = static_cast<long long>(std::floor((h.b + r.hv) / m.square));
        return ((i + j) & 1) ? m.albedo1 : m.albedo0;
    }

    // Direct light at a diffuse point: ambient plus every unoccluded light (one shadow ray each).
    Vec3 shade_diffuse(const Vec3& p, const Vec3& nf, const Vec3& albedo, double t, int& occluded) {
        Vec3 L = s.settings.ambient * albedo;
        const double eps = spawn_offset(p, t);
        const Vec3 origin = p + nf * eps;
        for (const Light& light : s.lights) {
            Vec3 l;
            double dist, falloff;
            if (light.directional) {
                l = -light.pos_or_dir;
                dist = std::numeric_limits<double>::infinity();
                falloff = 1;
            } else {
                Vec3 to = light.pos_or_dir - origin;
                double d2 = dot(to, to);
                dist = std::sqrt(d2);
                l = to * (1.0 / dist);
                falloff = 1.0 / d2;
            }
            double cos_theta = dot(nf, l);
            if (!(cos_theta > 0)) continue;  // the light is behind this side of the surface
            counts.shadow++;
            if (!(s.settings.faults & kNoShadows) &&
                s.bvh.occluded(Ray{origin, l}, Interval{0, dist * (1 - 1e-9)})) {
                occluded++;
                continue;
            }
            L += albedo * light.power * (kInvPi * cos_theta * falloff);
        }
        return L;
    }

    Vec3 trace(const Ray& ray, int depth, SampleInfo& info) {
        Hit h;
        if (!s.bvh.intersect(ray, Interval{0, std::numeric_limits<double>::infinity()}, h))
            return s.settings.background;
        const Prim& prim = s.bvh.prims[h.prim];
        const Material& m = s.materials[s.shape_material[prim.shape]];
        if (depth == 0) {
            info.shape = static_cast<int32_t>(prim.shape);
            info.material = static_cast<int32_t>(m.kind);
        }
        const Vec3 p = ray.o + ray.d * h.t;
        const Vec3 ng = s.bvh.normal(h, p);
        const double cos_d = dot(ray.d, ng);
        const bool front = cos_d < 0;
        const Vec3 nf = front ? ng : -ng;  // faces the incoming ray
        if (m.kind == MatKind::Diffuse || m.kind == MatKind::Checker) {
            int occluded = 0;
            Vec3 L = shade_diffuse(p, nf, albedo_at(m, h), h.t, occluded);
            if (depth == 0) info.occluded = occluded;
            return L;
        }
        if (depth >= s.settings.max_depth) return {0, 0, 0};  // as pbrt's Whitted integrator (and Mitsuba's)
        const double eps = spawn_offset(p, h.t);
        const Vec3 reflected = ray.d - nf * (2 * dot(ray.d, nf));
        if (m.kind == MatKind::Mirror) {
            counts.reflection++;
            info.reflection = true;
            return m.albedo0 * trace(Ray{p + nf * eps, normalize(reflected)}, depth + 1, info);
        }
        // Glass: exact unpolarised Fresnel; entering when the ray meets the front (normal) side.
        const double n1 = front ? m.ior_outside : m.ior_inside;
        const double n2 = front ? m.ior_inside : m.ior_outside;
        const double eta = n1 / n2;
        const double cos_i = std::min(1.0, std::fabs(cos_d));
        const double sin2_t = eta * eta * std::max(0.0, 1 - cos_i * cos_i);
        double F = 1, cos_t = 0;
        if (sin2_t < 1) {
            cos_t = std::sqrt(1 - sin2_t);
            double rs = (n1 * cos_i - n2 * cos_t) / (n1 * cos_i + n2 * cos_t);
            double rp = (n2 * cos_i - n1 * cos_t) / (n2 * cos_i + n1 * cos_t);
            F = 0.5 * (rs * rs + rp * rp);
        }
        if (s.settings.faults & kConstantFresnel) F = sin2_t < 1 ? 0.1 : 1.0;
        Vec3 L{0, 0, 0};
        if (F > 0) {
            counts.reflection++;
            info.reflection = true;
            L += trace(Ray{p + nf * eps, normalize(reflected)}, depth + 1, info) * F;
        }
        if (F < 1) {
            counts.refraction++;
            info.refraction = true;
            Vec3 dt = normalize(ray.d * eta + nf * (eta * cos_i - cos_t));
            // Radiance is compressed by (n1 / n2)^2 crossing into the denser side, as Mitsuba transports it.
            L += trace(Ray{p - nf * eps, dt}, depth + 1, info) * ((1 - F) * eta * eta);
        }
        return L;
    }

    Ray camera_ray(double px, double py) const {
        const Camera& c = s.camera;
        double sx = (2 * px / c.width - 1) * c.tan_x;
        double sy = (1 - 2 * py / c.height) * c.tan_y;
        return Ray{c.eye, normalize(c.forward + c.right * sx + c.up * sy)};
    }

    void render_pixel(int x, int y, const Outputs& out) {
        const Settings& st = s.settings;
        const int w = s.camera.width;
        const size_t pix = static_cast<size_t>(y) * w + x;
        const int k = static_cast<int>(std::lround(std::sqrt(static_cast<double>(st.spp))));
        const bool square = k * k == st.spp;
        Pcg32 rng(mix64(st.seed ^ mix64(pix)), mix64(pix + 0x51ED));
        double sum[3] = {0, 0, 0}, sum2[3] = {0, 0, 0};
        double refl = 0, refr = 0, occ = 0;
        for (int i = 0; i < st.spp; ++i) {
            double ox, oy;
            if (!st.jittered) {  // k x k sub-pixel centres, the points Mitsuba's stratified sampler uses unjittered
                ox = ((i % k) + 0.5) / k;
                oy = ((i / k) + 0.5) / k;
            } else if (square) {  // one uniform point in each of k x k strata
                ox = ((i % k) + rng.uniform()) / k;
                oy = ((i / k) + rng.uniform()) / k;
            } else {
                ox = rng.uniform();
                oy = rng.uniform();
            }
            SampleInfo info;
            counts.camera++;
            Vec3 L = trace(camera_ray(x + ox, y + oy), 0, info);
            if (!std::isfinite(L.x) || !std::isfinite(L.y) || !std::isfinite(L.z)) {
                counts.nonfinite++;  // never let a NaN or Inf reach the image
                L = {0, 0, 0};
            }
            const double c[3] = {L.x, L.y, L.z};
            for (int ch = 0; ch < 3; ++ch) { sum[ch] += c[ch]; sum2[ch] += c[ch] * c[ch]; }
            refl += info.reflection;
            refr += info.refraction;
            occ += info.occluded;
            if (i == 0) { out.shape_id[pix] = info.shape; out.material[pix] = info.material; }
        }
        const double n = st.spp;
        for (int ch = 0; ch < 3; ++ch) {
            double mean = sum[ch] / n;
            double var = n > 1 ? std::max(0.0, (sum2[ch] - n * mean * mean) / (n - 1)) / n : 0.0;
            out.image[3 * pix + ch] = static_cast<float>(mean);
            out.variance[3 * pix + ch] = static_cast<float>(var);
        }
        out.reflection[pix] = static_cast<float>(refl / n);
        out.refraction[pix] = static_cast<float>(refr / n);
        out.occluded[pix] = static_cast<float>(occ / n);
    }
};

}  // namespace

bool render(const SceneData& scene, const Outputs& out, Control& control, RayCounts& counts) {
    const int w = scene.camera.width, h = scene.camera.height;
    const int tiles_x = (w + kTile - 1) / kTile, tiles_y = (h + kTile - 1) / kTile;
    const int n_tiles = tiles_x * tiles_y;
    std::atomic<int> next{0};
    std::vector<RayCounts> per_thread(std::max(1, scene.settings.threads));
    auto work = [&](int t) {
        Tracer tracer{scene, {}};
        for (int tile; (tile = next.fetch_add(1)) < n_tiles;) {
            if (control.cancel.load(std::memory_order_relaxed)) break;
            const int tx = tile % tiles_x, ty = tile / tiles_x;
            const int y1 = std::min(h, (ty + 1) * kTile), x1 = std::min(w, (tx + 1) * kTile);
            for (int y = ty * kTile; y < y1; ++y)
                for (int x = tx * kTile; x < x1; ++x) tracer.render_pixel(x, y, out);
            control.pixels_done.fetch_add(static_cast<int64_t>(y1 - ty * kTile) * (x1 - tx * kTile), std::memory_order_relaxed);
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
