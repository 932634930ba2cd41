// One side of the bench's single-process A/B of two cores (reports/ab.py, `--against REV`): compiled once
// per source tree, with -Dwt=wtA -DAB_SIDE=A (or B), so that both cores link into one program without a
// clash, and the two alternate render by render inside one process. Two processes, even warm ones, move
// by 5-15 % against each other on this project's machines; one process alternating moves by about 1 %.
//
// A scene file is what reports/ab.py writes from tracer.render.flatten: three int32 (width, height,
// max_depth), six doubles (background, ambient), then ten arrays, each as int64 count, int32 kind (1 for
// int32 data, 0 for float64) and the data: camera, materials, lights, spheres, sphere shapes, rectangles,
// rectangle shapes, triangles, triangle shapes, shape materials. It is built the way the Python binding
// builds it (tracer/src/bindings.cpp), after checks of its own: the files come from validated scenes, and
// anything else (a truncated or foreign file) is refused.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdint>
#include <vector>

#include "scene.h"

#define AB_CAT2(a, b) a##b
#define AB_CAT(a, b) AB_CAT2(a, b)

using namespace wt;

namespace {
Vec3 v3(const double* p) { return {p[0], p[1], p[2]}; }
}  // namespace

// nullptr for a file that is not a whole, consistent scene file (the A/B program then says so and stops):
// the core is not handed data this loader has not checked.
extern "C" void* AB_CAT(ab_load_, AB_SIDE)(const char* path) {
    FILE* f = std::fopen(path, "rb");
    if (!f) return nullptr;
    std::fseek(f, 0, SEEK_END);
    const long size = std::ftell(f);
    std::fseek(f, 0, SEEK_SET);
    long left = size - 12 - 48;
    int32_t head[3];
    double bg[6];
    bool ok = left >= 0 && std::fread(head, 4, 3, f) == 3 && std::fread(bg, 8, 6, f) == 6;
    std::vector<std::vector<double>> d(10);
    std::vector<std::vector<int32_t>> iv(10);
    // Per array: its element type (1: int32) and its row length.
    const int32_t kinds[10] = {0, 0, 0, 0, 1, 0, 1, 0, 1, 1}, rows[10] = {14, 10, 7, 4, 1, 14, 1, 9, 1, 1};
    for (int k = 0; ok && k < 10; ++k) {
        int64_t n = -1;
        int32_t is_int = -1;
        ok = std::fread(&n, 8, 1, f) == 1 && std::fread(&is_int, 4, 1, f) == 1 && is_int == kinds[k] && n >= 0 &&
             n % rows[k] == 0 && n <= (left -= 12) / (is_int ? 4 : 8);
        if (!ok) break;
        left -= n * (is_int ? 4 : 8);
        if (is_int) { iv[k].resize(n); ok = std::fread(iv[k].data(), 4, n, f) == size_t(n); }
        else { d[k].resize(n); ok = std::fread(d[k].data(), 8, n, f) == size_t(n); }
    }
    std::fclose(f);
    ok = ok && left == 0 && d[0].size() == 14 && head[0] >= 1 && head[0] <= 16384 && head[1] >= 1 &&
         head[1] <= 16384 && head[2] >= 0 && head[2] <= 1024 && iv[4].size() * 4 == d[3].size() &&
         iv[6].size() * 14 == d[5].size() && iv[8].size() * 9 == d[7].size();
    for (size_t i = 0; ok && i < d[1].size(); i += 10) ok = d[1][i] >= 0 && d[1][i] <= 3;
    const size_t n_shapes = iv[9].size(), n_materials = d[1].size() / 10;
    for (int32_t m : iv[9]) ok = ok && m >= 0 && size_t(m) < n_materials;
    for (int k : {4, 6, 8})
        for (int32_t id : iv[k]) ok = ok && id >= 0 && size_t(id) < n_shapes;
    for (const auto& a : d)
        for (double x : a) ok = ok && std::isfinite(x);
    for (double x : bg) ok = ok && std::isfinite(x);
    if (!ok) return nullptr;
    auto* s = new SceneData();
    const double* c = d[0].data();
    s->camera = Camera{v3(c), v3(c + 3), v3(c + 6), v3(c + 9), c[12], c[13], head[0], head[1]};
    for (size_t i = 0; i + 10 <= d[1].size(); i += 10) {
        const double* m = d[1].data() + i;
        s->materials.push_back(Material{static_cast<MatKind>(int(m[0])), v3(m + 1), v3(m + 4), m[7], m[8], m[9]});
    }
    for (size_t i = 0; i + 7 <= d[2].size(); i += 7) {
        const double* l = d[2].data() + i;
        s->lights.push_back(Light{l[0] != 0, v3(l + 1), v3(l + 4)});
    }
    for (int32_t m : iv[9]) s->shape_material.push_back(m);
    Bvh& bvh = s->bvh;
    for (size_t q = 0; q < d[3].size() / 4; ++q) {
        bvh.spheres.push_back(Sphere{v3(&d[3][4 * q]), d[3][4 * q + 3]});
        bvh.prims.push_back({PrimKind::Sphere, uint32_t(q), uint32_t(iv[4][q])});
    }
    for (size_t q = 0; q < d[5].size() / 14; ++q) {
        const double* r = &d[5][14 * q];
        bvh.rects.push_back(Rect{v3(r), v3(r + 3), v3(r + 6), v3(r + 9), r[12], r[13]});
        bvh.prims.push_back({PrimKind::Rect, uint32_t(q), uint32_t(iv[6][q])});
    }
    for (size_t q = 0; q < d[7].size() / 9; ++q) {
        const double* t = &d[7][9 * q];
        const Vec3 a = v3(t), b = v3(t + 3), cc = v3(t + 6);
        bvh.triangles.push_back(Triangle{a, b - a, cc - a});
        bvh.prims.push_back({PrimKind::Triangle, uint32_t(q), uint32_t(iv[8][q])});
    }
    bvh.build();
    s->settings = Settings{head[2], 16, true, v3(bg), v3(bg + 3), 0, 2, 0};
    return s;
}

// One render into fresh zero-filled outputs (faulted in before the clock starts, the same for both
// sides); the core's seconds, and a checksum of the image and every variance plane.
extern "C" double AB_CAT(ab_render_, AB_SIDE)(void* handle, int spp, int threads, double* checksum) {
    SceneData& s = *static_cast<SceneData*>(handle);
    s.settings.spp = spp;
    s.settings.threads = threads;
    const size_t n = size_t(s.camera.width) * s.camera.height;
    std::vector<float> img(3 * n), var(3 * n), refl(n), refr(n), occ(n), comps(3 * kComponents * n),
        cvar(3 * kComponents * n);
    std::vector<int32_t> sid(n), mat(n);
    Outputs out{};
    out.w = s.camera.width;
    out.h = s.camera.height;
    out.image = img.data(); out.variance = var.data(); out.shape_id = sid.data(); out.material = mat.data();
    out.reflection = refl.data(); out.refraction = refr.data(); out.occluded = occ.data();
    out.components = comps.data(); out.component_variance = cvar.data();
    Control control;
    RayCounts counts;
    const auto t0 = std::chrono::steady_clock::now();
    render(s, out, control, counts);
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    double sum = 0;
    for (size_t k = 0; k < img.size(); ++k) sum += img[k] * double(1 + k % 7) + var[k];
    for (size_t k = 0; k < comps.size(); ++k) sum += comps[k] + cvar[k] * double(1 + k % 5);
    *checksum = sum;
    return seconds;
}
