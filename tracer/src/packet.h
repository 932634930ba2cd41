// Packets of kLanes rays intersected together, one SIMD value per coordinate (simd.h). Rays and
// primitive tests are double precision, with the tolerances of geometry.h; BVH boxes are tested in single
// precision, conservatively (packet.cpp).
#pragma once
#include "bvh.h"
#include "simd.h"

namespace wt {

constexpr int kLanes = kWidth;

struct alignas(64) Packet {
    double ox[kLanes], oy[kLanes], oz[kLanes];
    double dx[kLanes], dy[kLanes], dz[kLanes];
    double tmax[kLanes];
    double a[kLanes], b[kLanes];  // rectangle local coordinates of the closest hit
    int32_t prim[kLanes];         // closest hit so far, -1 for none
    unsigned active = 0;          // lanes that carry a ray; the others are never hit

    // Readies the packet for traversal: inactive lanes get a harmless ray with tmax = -1 (their data may be
    // stale), and the hit records are reset.
    void finish() {
        for (int k = 0; k < kLanes; ++k) {
            const bool on = (active >> k) & 1u;
            ox[k] = on ? ox[k] : 0.0; oy[k] = on ? oy[k] : 0.0; oz[k] = on ? oz[k] : 0.0;
            dx[k] = on ? dx[k] : 0.0; dy[k] = on ? dy[k] : 0.0; dz[k] = on ? dz[k] : 1.0;
            tmax[k] = on ? tmax[k] : -1.0;
        }
        for (int k = 0; k < kLanes; ++k) {
            prim[k] = -1;
            a[k] = b[k] = 0;
        }
    }
};

// Closest hits for every active lane (prim, tmax, a, b). Rays start at t > 0. Call finish() first.
void intersect_packet(const Bvh& bvh, Packet& p);
// Any hit in (0, tmax) per active lane: returns the blocked lanes (bit k for lane k). Call finish() first.
unsigned occluded_packet(const Bvh& bvh, Packet& p);

}  // namespace wt
