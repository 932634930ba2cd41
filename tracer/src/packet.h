// Packets of kLanes rays intersected together: the lane loops below are written so that GCC turns them
// into SIMD (AVX-512 holds 8 doubles); the math and its tolerances are those of geometry.h.
#pragma once
#include "bvh.h"

namespace wt {

constexpr int kLanes = 8;

struct alignas(64) Packet {
    double ox[kLanes], oy[kLanes], oz[kLanes];
    double dx[kLanes], dy[kLanes], dz[kLanes];
    double ix[kLanes], iy[kLanes], iz[kLanes];  // safe inverse directions for slab tests
    double tmax[kLanes];
    int32_t prim[kLanes];  // closest hit so far, -1 for none
    double a[kLanes], b[kLanes];
    int n = 0;  // live lanes; finish() makes the rest repeat lane 0 with tmax = -1 (they never hit)

    void set(int k, const Ray& r, double t_hi) {
        ox[k] = r.o.x; oy[k] = r.o.y; oz[k] = r.o.z;
        dx[k] = r.d.x; dy[k] = r.d.y; dz[k] = r.d.z;
        tmax[k] = t_hi;
    }
    // Pads the unused lanes and computes the inverse directions of all lanes at once (one vector division
    // instead of three scalar ones per ray). A zero component would give 0 * inf = NaN in the slab test; a
    // huge finite inverse gives the right answer (the slab is either always or never crossed).
    void finish() {
        for (int k = n; k < kLanes; ++k) {
            ox[k] = ox[0]; oy[k] = oy[0]; oz[k] = oz[0]; dx[k] = dx[0]; dy[k] = dy[0]; dz[k] = dz[0];
            tmax[k] = -1;
        }
        for (int k = 0; k < kLanes; ++k) {
            ix[k] = std::fabs(dx[k]) < 1e-300 ? std::copysign(1e300, dx[k]) : 1.0 / dx[k];
            iy[k] = std::fabs(dy[k]) < 1e-300 ? std::copysign(1e300, dy[k]) : 1.0 / dy[k];
            iz[k] = std::fabs(dz[k]) < 1e-300 ? std::copysign(1e300, dz[k]) : 1.0 / dz[k];
            prim[k] = -1;
            a[k] = b[k] = 0;
        }
    }
};

// Closest hits for every lane (prim, tmax, a, b). Rays start at t > 0.
void intersect_packet(const Bvh& bvh, Packet& p);
// Any hit in (0, tmax) per lane: occluded[k] = 1 when lane k is blocked.
void occluded_packet(const Bvh& bvh, Packet& p, int32_t* occluded);

}  // namespace wt
