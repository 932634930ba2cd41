// The bench's intersect-only measure (reports/bench.py, part "embree"): one centred camera ray per pixel
// in 4 x 4 pixel packets, closest hits only, no shading and no film: the work Embree's rtcIntersect16 does
// in the Embree anchor on the same rays, so that traversal is compared with traversal. (The render's own
// figure adds shading, the film and its output buffers.)
#include <atomic>
#include <chrono>

#include "camera.h"
#include "threads.h"

namespace wt {

PrimaryStats intersect_primary(const SceneData& s, int threads) {
    static_assert(kLanes == 16, "a packet is a 4 x 4 tile");
    const Camera& c = s.camera;
    const int tiles_x = (c.width + 3) / 4, tiles_y = (c.height + 3) / 4, n_tiles = tiles_x * tiles_y;
    std::atomic<int> next{0};
    std::atomic<int64_t> hits{0};
    auto work = [&](int) {
        alignas(64) Packet p;
        alignas(64) double px[kLanes], py[kLanes];
        int64_t local = 0;
        for (int tile; (tile = next.fetch_add(1, std::memory_order_relaxed)) < n_tiles;) {
            const int x0 = (tile % tiles_x) * 4, y0 = (tile / tiles_x) * 4;
            p.active = 0;
            for (int l = 0; l < kLanes; ++l) {
                const int x = x0 + l % 4, y = y0 + l / 4;
                p.active |= unsigned(x < c.width && y < c.height) << l;
                px[l] = x + 0.5;
                py[l] = y + 0.5;
            }
            camera_rays(c, px, py, p);  // the render's own camera rays (camera.h)
            p.finish();
            intersect_packet(s.bvh, p);
            for (int l = 0; l < kLanes; ++l) local += ((p.active >> l) & 1u) && p.prim[l] >= 0;
        }
        hits += local;
    };
    const auto t0 = std::chrono::steady_clock::now();
    on_threads(std::max(1, threads), work);
    return {std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), hits.load()};
}

}  // namespace wt
