// The single-process A/B driver (reports/anchors/ab_side.cpp has the sides):
//     ab SCENE_FILE SPP THREADS REPEATS
// Renders the scene with core A and core B alternately (A B, B A, ...) after one warm-up render each,
// and prints one JSON line: each side's median seconds, the median of the per-pair ratios B / A, and
// whether the two images' checksums agreed on every render.
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <vector>

extern "C" void* ab_load_A(const char*);
extern "C" void* ab_load_B(const char*);
extern "C" double ab_render_A(void*, int, int, double*);
extern "C" double ab_render_B(void*, int, int, double*);

static double median(std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return v.size() % 2 ? v[v.size() / 2] : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]);
}

int main(int argc, char** argv) {
    if (argc != 5) {
        std::fprintf(stderr, "usage: ab SCENE_FILE SPP THREADS REPEATS\n");
        return 2;
    }
    const int spp = std::atoi(argv[2]), threads = std::atoi(argv[3]), repeats = std::atoi(argv[4]);
    void* a = ab_load_A(argv[1]);
    void* b = ab_load_B(argv[1]);
    if (!a || !b || spp < 1 || threads < 1 || repeats < 1) {
        std::fprintf(stderr, "ab: cannot read %s, or bad arguments\n", argv[1]);
        return 2;
    }
    double ca = 0, cb = 0;
    ab_render_A(a, spp, threads, &ca);
    ab_render_B(b, spp, threads, &cb);
    bool same = ca == cb;
    std::vector<double> ta, tb, ratio;
    for (int i = 0; i < repeats; ++i) {
        double x, y;
        if (i % 2 == 0) { x = ab_render_A(a, spp, threads, &ca); y = ab_render_B(b, spp, threads, &cb); }
        else { y = ab_render_B(b, spp, threads, &cb); x = ab_render_A(a, spp, threads, &ca); }
        same = same && ca == cb;
        ta.push_back(x);
        tb.push_back(y);
        ratio.push_back(y / x);
    }
    std::printf("{\"a_seconds\": %.6f, \"b_seconds\": %.6f, \"ratio\": %.6f, \"same_image\": %s}\n", median(ta),
                median(tb), median(ratio), same ? "true" : "false");
    return 0;
}
