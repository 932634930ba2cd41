// The Whitted ray tree, traced a generation at a time per tile.
//
// Whitted's radiance is linear in the weights along the tree: L = sum over the tree's diffuse hits of
// (product of the specular weights above) x (ambient + unshadowed lights) + background at misses. So
// instead of recursing ray by ray, each tile keeps a queue of rays with their weights; a generation is
// intersected in packets of kLanes coherent rays, shaded ray by ray (pushing one shadow ray per light and
// the reflected / refracted children), and its shadow rays are tested in packets too. Same sum, same
// depth rule, and a fixed order inside each tile: bit-identical images for any thread count.
#include <algorithm>
#include <cmath>
#include <cstring>
#include <thread>
#include <type_traits>

#include "packet.h"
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

struct PathRay {
    Ray ray;
    Vec3 weight;      // product of the specular weights from the camera to this ray
    uint32_t sample;  // index into the tile's samples
    int depth;
};

struct ShadowRay {
    Ray ray;
    double tmax;
    Vec3 contribution;  // added to the sample when the light is reached
    uint32_t sample;
    bool first;         // from the camera ray's own (diffuse) hit: counts towards the occlusion AOV
};

// All-zero is the initial state (shape and material are stored plus one, 0 for "no hit yet"), so a
// batch's states are cleared with one memset: clearing them member by member showed up in profiles.
struct SampleState {
    Vec3 L;
    uint8_t reflection, refraction;
    int32_t occluded;
    int32_t shape1, material1;
};
static_assert(std::is_trivially_copyable_v<SampleState>);

struct TileTracer {
    const SceneData& s;
    RayCounts counts;
    std::vector<PathRay> queue, next;
    std::vector<ShadowRay> shadows;
    std::vector<SampleState> samples;
    std::vector<Hit> hits;
    std::vector<int32_t> blocked;

    explicit TileTracer(const SceneData& scene) : s(scene) {}

    Vec3 albedo_at(const Material& m, const Hit& h) const {
        if (m.kind != MatKind::Checker) return m.albedo0;
        const Rect& r = s.bvh.rects[s.bvh.prims[h.prim].index];
        // Squares are counted from the rectangle's (-u, -v) corner; that corner's square has albedo0.
        long long i = static_cast<long long>(std::floor((h.a + r.hu) / m.square));
        long long j = static_cast<long long>(std::floor((h.b + r.hv) / m.square));
        return ((i + j) & 1) ? m.albedo1 : m.albedo0;
    }

    std::vector<double> cam_x, cam_y, cam_dx, cam_dy, cam_dz;

    // The camera rays of a batch from their raster points, in one vectorisable loop (the square roots and
    // divisions of the normalisation were the hottest scalar instructions).
    void camera_rays(size_t nq) {
        const Camera& c = s.camera;
        cam_dx.resize(nq);
        cam_dy.resize(nq);
        cam_dz.resize(nq);
        const double ax = 2.0 / c.width * c.tan_x, ay = 2.0 / c.height * c.tan_y;
        for (size_t q = 0; q < nq; ++q) {
            double sx = cam_x[q] * ax - c.tan_x;
            double sy = c.tan_y - cam_y[q] * ay;
            double x = c.forward.x + c.right.x * sx + c.up.x * sy;
            double y = c.forward.y + c.right.y * sx + c.up.y * sy;
            double z = c.forward.z + c.right.z * sx + c.up.z * sy;
            double inv = 1.0 / std::sqrt(x * x + y * y + z * z);
            cam_dx[q] = x * inv;
            cam_dy[q] = y * inv;
            cam_dz[q] = z * inv;
        }
        for (size_t q = 0; q < nq; ++q) {
            PathRay& pr = queue[q];
            pr.ray = Ray{c.eye, Vec3{cam_dx[q], cam_dy[q], cam_dz[q]}};
            pr.weight = Vec3{1, 1, 1};
            pr.depth = 0;
        }
    }

    void intersect_all() {
        hits.resize(queue.size());
        Packet p;
        for (size_t base = 0; base < queue.size(); base += kLanes) {
            p.n = static_cast<int>(std::min<size_t>(kLanes, queue.size() - base));
            for (int k = 0; k < p.n; ++k) p.set(k, queue[base + k].ray, std::numeric_limits<double>::infinity());
            p.finish();
            intersect_packet(s.bvh, p);
            for (int k = 0; k < p.n; ++k)
                hits[base + k] = Hit{p.tmax[k], static_cast<uint32_t>(p.prim[k]), p.a[k], p.b[k]};
            for (int k = 0; k < p.n; ++k)
                if (p.prim[k] < 0) hits[base + k].t = -1;  // a miss
        }
    }

    void test_shadows() {
        blocked.resize(shadows.size());
        Packet p;
        int32_t occ[kLanes];
        for (size_t base = 0; base < shadows.size(); base += kLanes) {
            p.n = static_cast<int>(std::min<size_t>(kLanes, shadows.size() - base));
            for (int k = 0; k < p.n; ++k) p.set(k, shadows[base + k].ray, shadows[base + k].tmax);
            p.finish();
            if (s.settings.faults & kNoShadows) {
                for (int k = 0; k < kLanes; ++k) occ[k] = 0;
            } else {
                occluded_packet(s.bvh, p, occ);
            }
            for (int k = 0; k < p.n; ++k) blocked[base + k] = occ[k];
        }
    }

    // One ray's hit: background, or direct light (as shadow rays), or the specular children.
    void shade(const PathRay& pr, const Hit& h) {
        SampleState& st = samples[pr.sample];
        if (h.t < 0) {
            st.L += pr.weight * s.settings.background;
            return;
        }
        const Ray& ray = pr.ray;
        const Prim& prim = s.bvh.prims[h.prim];
        const Material& m = s.materials[s.shape_material[prim.shape]];
        if (pr.depth == 0 && st.shape1 == 0) {
            st.shape1 = static_cast<int32_t>(prim.shape) + 1;
            st.material1 = static_cast<int32_t>(m.kind) + 1;
        }
        const Vec3 p = ray.o + ray.d * h.t;
        const Vec3 ng = s.bvh.normal(h, p);
        const double cos_d = dot(ray.d, ng);
        const bool front = cos_d < 0;
        const Vec3 nf = front ? ng : -ng;  // faces the incoming ray
        const double eps = spawn_offset(p, h.t);
        if (m.kind == MatKind::Diffuse || m.kind == MatKind::Checker) {
            const Vec3 albedo = albedo_at(m, h);
            st.L += pr.weight * s.settings.ambient * albedo;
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
                shadows.push_back(ShadowRay{Ray{origin, l}, dist * (1 - 1e-9),
                                            pr.weight * albedo * light.power * (kInvPi * cos_theta * falloff),
                                            pr.sample, pr.depth == 0});
            }
            return;
        }
        if (pr.depth >= s.settings.max_depth) return;  // black, as pbrt's Whitted integrator (and Mitsuba's)
        const Vec3 reflected = normalize(ray.d - nf * (2 * dot(ray.d, nf)));
        if (m.kind == MatKind::Mirror) {
            st.reflection = true;
            counts.reflection++;
            next.push_back(PathRay{Ray{p + nf * eps, reflected}, pr.weight * m.albedo0, pr.sample, pr.depth + 1});
            return;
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
        if (F > 0) {
            st.reflection = true;
            counts.reflection++;
            next.push_back(PathRay{Ray{p + nf * eps, reflected}, pr.weight * F, pr.sample, pr.depth + 1});
        }
        if (F < 1) {
            st.refraction = true;
            counts.refraction++;
            Vec3 dt = normalize(ray.d * eta + nf * (eta * cos_i - cos_t));
            // Radiance is compressed by (n1 / n2)^2 crossing into the denser side, as Mitsuba transports it.
            next.push_back(PathRay{Ray{p - nf * eps, dt}, pr.weight * ((1 - F) * eta * eta), pr.sample,
                                   pr.depth + 1});
        }
    }

    struct PixelSums {
        double sum[3] = {0, 0, 0}, sum2[3] = {0, 0, 0}, refl = 0, refr = 0, occ = 0;
    };
    std::vector<PixelSums> sums;
    std::vector<Pcg32> rngs;

    void render_tile(int x0, int y0, int x1, int y1, const Outputs& out) {
        const Settings& st = s.settings;
        const int tw = x1 - x0, th = y1 - y0, npix = tw * th, spp = st.spp;
        const int k = static_cast<int>(std::lround(std::sqrt(static_cast<double>(spp))));
        const bool square = k * k == spp;
        sums.assign(npix, PixelSums{});
        rngs.clear();
        for (int j = 0; j < npix; ++j) {
            const uint64_t pix = static_cast<uint64_t>(y0 + j / tw) * s.camera.width + (x0 + j % tw);
            rngs.emplace_back(mix64(st.seed ^ mix64(pix)), mix64(pix + 0x51ED));
        }
        // Samples go in batches (about 4096 camera rays) so memory stays flat for any spp. Within a batch
        // the order is sample-major: consecutive rays are neighbouring pixels at the same sub-pixel point,
        // so a packet's rays are coherent. Each pixel's generator runs through its samples in order.
        const int batch = std::max(1, 4096 / npix);
        for (int i0 = 0; i0 < spp; i0 += batch) {
            const int nb = std::min(batch, spp - i0);
            samples.resize(static_cast<size_t>(npix) * nb);
            std::memset(static_cast<void*>(samples.data()), 0, samples.size() * sizeof(SampleState));
            const size_t nq = static_cast<size_t>(npix) * nb;
            queue.resize(nq);
            cam_x.resize(nq);
            cam_y.resize(nq);
            for (int i = i0; i < i0 + nb; ++i) {
                const int si = i % k, sj = i / k;  // the sample's stratum (hoisted: integer division is slow)
                size_t q = static_cast<size_t>(i - i0) * npix;
                for (int yy = 0, j = 0; yy < th; ++yy) {
                    for (int xx = 0; xx < tw; ++xx, ++j, ++q) {
                        double ox, oy;
                        if (!st.jittered) {  // k x k sub-pixel centres: Mitsuba's unjittered stratified points
                            ox = (si + 0.5) / k;
                            oy = (sj + 0.5) / k;
                        } else if (square) {  // one uniform point in each of k x k strata
                            ox = (si + rngs[j].uniform()) / k;
                            oy = (sj + rngs[j].uniform()) / k;
                        } else {
                            ox = rngs[j].uniform();
                            oy = rngs[j].uniform();
                        }
                        cam_x[q] = x0 + xx + ox;
                        cam_y[q] = y0 + yy + oy;
                        queue[q].sample = static_cast<uint32_t>(j * nb + (i - i0));
                    }
                }
            }
            camera_rays(nq);
            counts.camera += queue.size();
            while (!queue.empty()) {
                intersect_all();
                next.clear();
                shadows.clear();
                for (size_t r = 0; r < queue.size(); ++r) shade(queue[r], hits[r]);
                test_shadows();
                counts.shadow += shadows.size();
                for (size_t r = 0; r < shadows.size(); ++r) {
                    const ShadowRay& sr = shadows[r];
                    if (!blocked[r]) samples[sr.sample].L += sr.contribution;
                    else if (sr.first) samples[sr.sample].occluded++;
                }
                queue.swap(next);
            }
            for (int j = 0; j < npix; ++j) {
                PixelSums& ps = sums[j];
                for (int i = 0; i < nb; ++i) {
                    const SampleState& ss = samples[static_cast<size_t>(j) * nb + i];
                    Vec3 L = ss.L;
                    if (!std::isfinite(L.x) || !std::isfinite(L.y) || !std::isfinite(L.z)) {
                        counts.nonfinite++;  // never let a NaN or Inf reach the image
                        L = {0, 0, 0};
                    }
                    const double c[3] = {L.x, L.y, L.z};
                    for (int ch = 0; ch < 3; ++ch) { ps.sum[ch] += c[ch]; ps.sum2[ch] += c[ch] * c[ch]; }
                    ps.refl += ss.reflection;
                    ps.refr += ss.refraction;
                    ps.occ += ss.occluded;
                }
                if (i0 == 0) {
                    const size_t pix = static_cast<size_t>(y0 + j / tw) * s.camera.width + (x0 + j % tw);
                    out.shape_id[pix] = samples[static_cast<size_t>(j) * nb].shape1 - 1;
                    out.material[pix] = samples[static_cast<size_t>(j) * nb].material1 - 1;
                }
            }
        }
        for (int j = 0; j < npix; ++j) {
            const size_t pix = static_cast<size_t>(y0 + j / tw) * s.camera.width + (x0 + j % tw);
            const PixelSums& ps = sums[j];
            const double n = spp;
            for (int ch = 0; ch < 3; ++ch) {
                double mean = ps.sum[ch] / n;
                double var = n > 1 ? std::max(0.0, (ps.sum2[ch] - n * mean * mean) / (n - 1)) / n : 0.0;
                out.image[3 * pix + ch] = static_cast<float>(mean);
                out.variance[3 * pix + ch] = static_cast<float>(var);
            }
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
