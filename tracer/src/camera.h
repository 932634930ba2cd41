// The pinhole camera's rays for a packet of raster points: shared by the render (tile.h) and the bench's
// traversal-alone measure (primary.cpp), so that both trace the very same rays.
#pragma once
#include <limits>

#include "packet.h"
#include "scene.h"
#include "simd.h"

namespace wt {

// The direction through raster point (px, py) before normalisation, as camera_rays makes it for a packet
// (pixels.h's frustum lists bound those rays with it).
inline Vec3 camera_direction(const Camera& c, double px, double py) {
    const double ax = 2.0 / c.width * c.tan_x, ay = 2.0 / c.height * c.tan_y;
    return c.forward + c.right * (px * ax - c.tan_x) + c.up * (c.tan_y - py * ay);
}

// Origins, unit directions and tmax = inf for raster points (px, py) of all kLanes lanes.
inline void camera_rays(const Camera& c, const double* px, const double* py, Packet& p) {
    const double ax = 2.0 / c.width * c.tan_x, ay = 2.0 / c.height * c.tan_y;
    const V sx = V::load(px) * V(ax) - V(c.tan_x);
    const V sy = V(c.tan_y) - V::load(py) * V(ay);
    const V3 dir = V3::splat(c.forward.x, c.forward.y, c.forward.z) +
                   V3::splat(c.right.x, c.right.y, c.right.z) * sx + V3::splat(c.up.x, c.up.y, c.up.z) * sy;
    (dir * rsqrt(dot(dir, dir))).store(p.dx, p.dy, p.dz);
    V3::splat(c.eye.x, c.eye.y, c.eye.z).store(p.ox, p.oy, p.oz);
    V(std::numeric_limits<double>::infinity()).store(p.tmax);
}

}  // namespace wt
