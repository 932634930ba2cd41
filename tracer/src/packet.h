// Packets of kLanes rays intersected together, one SIMD value per coordinate (simd.h). Rays and
// primitive tests are double precision, with the tolerances of geometry.h; BVH boxes are tested in single
// precision, conservatively (packet.cpp).
#pragma once
#include <vector>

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
        const V zero(0.0);
        static_assert(kLanes < 32, "a lane mask of kLanes bits");
        if (active != (1u << kLanes) - 1) finish_inactive();
        store_where((1u << kLanes) - 1, -1, prim);
        zero.store(a);
        zero.store(b);
    }
    void finish_inactive() {  // a packet with every lane active (most camera packets) has nothing to clear
        const V zero(0.0);
        select(active, V::load(ox), zero).store(ox);
        select(active, V::load(oy), zero).store(oy);
        select(active, V::load(oz), zero).store(oz);
        select(active, V::load(dx), zero).store(dx);
        select(active, V::load(dy), zero).store(dy);
        select(active, V::load(dz), V(1.0)).store(dz);
        select(active, V::load(tmax), V(-1.0)).store(tmax);
    }
};

// Closest hits for every active lane (prim, tmax, a, b). Rays start at t > 0. Call finish() first.
void intersect_packet(const Bvh& bvh, Packet& p);
// Any hit in (0, tmax) per active lane: returns the blocked lanes (bit k for lane k). Call finish() first.
unsigned occluded_packet(const Bvh& bvh, Packet& p);

// The leaves that the rays from eye through a quadrilateral of directions (a camera's raster rectangle) may
// reach, in the order in which the closest-hit walk meets them for one octant of directions (bit a of
// negative: a negative direction along axis a). A camera packet of that rectangle and octant tests these
// leaves in turn instead of walking the tree, with the same tests in the same order (packet.cpp).
struct LeafList {
    std::vector<uint32_t> leaves;
    unsigned negative = 0;
    bool tree = false;  // given up on: walk the tree
};
// Past max_nodes nodes visited or max_leaves leaves the list is given up on (out.tree): it would cost more
// than the walks it spares.
void frustum_leaves(const Bvh& bvh, const Vec3& eye, const Vec3 (&corners)[4], unsigned negative, int max_nodes,
                    int max_leaves, LeafList& out);
// The leaves of `from` that a frustum inside from's own may reach, in the same order (given up on past
// max_leaves, or when from was).
void filter_leaves(const Bvh& bvh, const Vec3& eye, const Vec3 (&corners)[4], const LeafList& from, int max_leaves,
                   LeafList& out);
// intersect_packet through a list (the same results); the tree walk for a packet of another octant.
void intersect_packet_listed(const Bvh& bvh, Packet& p, const LeafList& list);

}  // namespace wt
