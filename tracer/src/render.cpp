// render(): the whole image, tiles spread over threads. A tile's pixels are in pixels.h, its rays in tile.h.
#include <atomic>
#include <vector>

#include "threads.h"
#include "pixels.h"

namespace wt {

bool render(const SceneData& scene, const Outputs& out, Control& control, RayCounts& counts) {
    const int w = scene.camera.width, h = scene.camera.height;
    const int tiles_x = (w + kTile - 1) / kTile, tiles_y = (h + kTile - 1) / kTile;
    const int n_tiles = tiles_x * tiles_y;
    std::atomic<int> next{0};
    std::vector<RayCounts> per_thread(std::max(1, std::min(scene.settings.threads, n_tiles)));
    auto work = [&](int t) {
        TileRenderer<false> tracer(scene);
        tracer.stop = &control.cancel;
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
    on_threads(static_cast<int>(per_thread.size()), work);
    for (const auto& c : per_thread) counts.add(c);
    return !control.cancel.load();
}

}  // namespace wt
