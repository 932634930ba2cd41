// explain(): one camera sample traced by the recording build of the tile tracer (tile.h). The only file
// that instantiates it, and the only one WT_RECORDER reaches (CMakeLists.txt).
#include <vector>

#include "pixels.h"

namespace wt {

bool explain(const SceneData& scene, Recording& rec) {
#if WT_RECORDER
    // The pixel as a one-pixel tile, through the same render_tile: its samples are the render's samples
    // (same generator keys, same strata, same packets when spp fills whole packets). At spp below kLanes
    // the render packs neighbouring pixels into one packet; a lane's result does not depend on its
    // neighbours (lanes never mix), so tracing the pixel alone gives the same values.
    TileRenderer<true> tracer(scene);
    tracer.rec = &rec;
    rec.nodes.clear();
    std::vector<float> img(3), var(3), comps(3 * kComponents), cvar(3 * kComponents), fl(3);
    std::vector<int32_t> ids(2);
    Outputs out{};
    out.x0 = rec.x; out.y0 = rec.y; out.w = 1; out.h = 1;
    out.image = img.data(); out.variance = var.data(); out.shape_id = ids.data(); out.material = ids.data() + 1;
    out.reflection = fl.data(); out.refraction = fl.data() + 1; out.occluded = fl.data() + 2;
    out.components = comps.data(); out.component_variance = cvar.data();
    tracer.render_tile(rec.x, rec.y, rec.x + 1, rec.y + 1, out);
    return true;
#else  // built with -DTRACER_RECORDER=OFF (reports/bench.py measures the render without it)
    (void)scene; (void)rec;
    return false;
#endif
}

}  // namespace wt
