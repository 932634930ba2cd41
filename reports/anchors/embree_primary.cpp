// The Embree anchor of `make bench`: builds a triangle mesh with Embree 3 (default quality) and traces one
// primary ray per pixel centre in 16-ray packets (rtcIntersect16 on 4 x 4 pixel tiles), intersection only,
// ray generation included. The bench runs it beside the tracer on the same mesh, camera and rays.
//
//   embree_primary MESH.bin WIDTH HEIGHT THREADS REPEATS ex ey ez fx fy fz rx ry rz ux uy uz tan_x tan_y
//
// MESH.bin: uint32 vertex count, uint32 triangle count, float32 x y z per vertex, uint32 i j k per triangle.
// Prints one JSON line: the median build and trace seconds, rays, hits.
#include <embree3/rtcore.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <thread>
#include <vector>

namespace {

double now() {
    return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

double median(std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return v[v.size() / 2];
}

}  // namespace

int main(int argc, char** argv) {
    if (argc != 20) {
        std::fprintf(stderr, "usage: embree_primary MESH.bin W H THREADS REPEATS eye(3) forward(3) right(3) up(3) tan_x tan_y\n");
        return 2;
    }
    FILE* f = std::fopen(argv[1], "rb");
    if (!f) { std::perror(argv[1]); return 2; }
    uint32_t nv = 0, nt = 0;
    if (std::fread(&nv, 4, 1, f) != 1 || std::fread(&nt, 4, 1, f) != 1) return 2;
    std::vector<float> verts(3 * size_t(nv));
    std::vector<uint32_t> tris(3 * size_t(nt));
    if (std::fread(verts.data(), 4, verts.size(), f) != verts.size() ||
        std::fread(tris.data(), 4, tris.size(), f) != tris.size()) return 2;
    std::fclose(f);
    const int W = std::atoi(argv[2]), H = std::atoi(argv[3]), threads = std::atoi(argv[4]), repeats = std::atoi(argv[5]);
    float c[14];
    for (int i = 0; i < 14; ++i) c[i] = static_cast<float>(std::atof(argv[6 + i]));
    const float *eye = c, *fw = c + 3, *rt = c + 6, *up = c + 9, tx = c[12], ty = c[13];

    const std::string cfg = "threads=" + std::to_string(threads);
    RTCDevice device = rtcNewDevice(cfg.c_str());
    std::vector<double> builds, traces;
    RTCScene scene = nullptr;
    for (int rep = 0; rep < repeats; ++rep) {  // the build, timed from buffers to a committed scene
        if (scene) rtcReleaseScene(scene);
        const double t0 = now();
        scene = rtcNewScene(device);
        RTCGeometry geom = rtcNewGeometry(device, RTC_GEOMETRY_TYPE_TRIANGLE);
        float* vb = static_cast<float*>(rtcSetNewGeometryBuffer(geom, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3,
                                                               3 * sizeof(float), nv));
        std::copy(verts.begin(), verts.end(), vb);
        uint32_t* ib = static_cast<uint32_t*>(rtcSetNewGeometryBuffer(geom, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3,
                                                                     3 * sizeof(uint32_t), nt));
        std::copy(tris.begin(), tris.end(), ib);
        rtcCommitGeometry(geom);
        rtcAttachGeometry(scene, geom);
        rtcReleaseGeometry(geom);
        rtcCommitScene(scene);
        builds.push_back(now() - t0);
    }
    const int tiles_x = (W + 3) / 4, tiles_y = (H + 3) / 4, n_tiles = tiles_x * tiles_y;
    std::atomic<long long> hits{0};
    for (int rep = 0; rep < repeats; ++rep) {
        std::atomic<int> next{0};
        hits = 0;
        auto work = [&]() {
            RTCIntersectContext ctx;
            rtcInitIntersectContext(&ctx);
            long long local = 0;
            alignas(64) RTCRayHit16 rh;
            alignas(64) int valid[16];
            for (int tile; (tile = next.fetch_add(1)) < n_tiles;) {
                const int x0 = (tile % tiles_x) * 4, y0 = (tile / tiles_x) * 4;
                for (int l = 0; l < 16; ++l) {
                    const int x = x0 + l % 4, y = y0 + l / 4;
                    valid[l] = (x < W && y < H) ? -1 : 0;
                    const float sx = (2.0f * (x + 0.5f) / W - 1.0f) * tx, sy = (1.0f - 2.0f * (y + 0.5f) / H) * ty;
                    float d[3];
                    for (int k = 0; k < 3; ++k) d[k] = fw[k] + sx * rt[k] + sy * up[k];
                    const float inv = 1.0f / std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
                    rh.ray.org_x[l] = eye[0]; rh.ray.org_y[l] = eye[1]; rh.ray.org_z[l] = eye[2];
                    rh.ray.dir_x[l] = d[0] * inv; rh.ray.dir_y[l] = d[1] * inv; rh.ray.dir_z[l] = d[2] * inv;
                    rh.ray.tnear[l] = 0.0f; rh.ray.tfar[l] = 1e30f; rh.ray.time[l] = 0.0f;
                    rh.ray.mask[l] = ~0u; rh.ray.flags[l] = 0; rh.ray.id[l] = l;
                    rh.hit.geomID[l] = RTC_INVALID_GEOMETRY_ID; rh.hit.instID[0][l] = RTC_INVALID_GEOMETRY_ID;
                }
                rtcIntersect16(valid, scene, &ctx, &rh);
                for (int l = 0; l < 16; ++l) local += valid[l] && rh.hit.geomID[l] != RTC_INVALID_GEOMETRY_ID;
            }
            hits += local;
        };
        const double t0 = now();
        std::vector<std::thread> pool;
        for (int t = 1; t < threads; ++t) pool.emplace_back(work);
        work();
        for (auto& th : pool) th.join();
        traces.push_back(now() - t0);
    }
    std::printf("{\"build_seconds\": %.6f, \"trace_seconds\": %.6f, \"rays\": %d, \"hits\": %lld, \"triangles\": %u}\n",
                median(builds), median(traces), W * H, hits.load(), nt);
    rtcReleaseScene(scene);
    rtcReleaseDevice(device);
    return 0;
}
