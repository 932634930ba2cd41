// A bounding volume hierarchy over all primitives (spheres, rectangles, triangles), built with the
// binned surface-area heuristic and flattened depth-first for traversal.
#pragma once
#include <memory>
#include <type_traits>
#include <utility>
#include <vector>

#include "geometry.h"

namespace wt {

// Traversal keeps one stack entry per level, so the build never makes a deeper tree: below
// kMedianDepth it splits at the median (halving the list), which bounds the depth for any input.
constexpr int kMaxBvhDepth = 96;
constexpr int kMedianDepth = 48;

enum class PrimKind : uint8_t { Sphere, Rect, Triangle };

struct Prim {
    PrimKind kind;
    uint32_t index;  // into the kind's array
    uint32_t shape;  // scene shape id (material and AOV)
};

// 32 bytes, two to a cache line. The box is single precision, rounded outwards from the double box, so
// it still contains the primitive; the traversal's float slab test accounts for its own rounding.
struct alignas(32) BvhNode {
    float lo[3], hi[3];
    uint32_t first;  // leaf: first prim; inner: index of the second child (the first follows the node)
    uint16_t count;  // leaf: prim count; 0 for inner nodes
    uint8_t axis;
    uint8_t triangles_only;  // leaf: every prim is a triangle (the traversal skips the kind dispatch)
    void set_box(const Aabb& b);
};

// A std::vector whose resize leaves new elements default-initialised (unwritten, for these plain
// structs): the build writes every element itself, and zeroing its 100 MB first showed in its profile.
template <class T>
struct NoInitAllocator : std::allocator<T> {
    template <class U>
    struct rebind { using other = NoInitAllocator<U>; };
    NoInitAllocator() = default;
    template <class U>
    NoInitAllocator(const NoInitAllocator<U>&) noexcept {}
    template <class U>
    void construct(U* p) noexcept(std::is_nothrow_default_constructible<U>::value) { ::new (static_cast<void*>(p)) U; }
    template <class U, class... A>
    void construct(U* p, A&&... a) { ::new (static_cast<void*>(p)) U(std::forward<A>(a)...); }
};
template <class T>
using Buffer = std::vector<T, NoInitAllocator<T>>;

class Bvh {
public:
    std::vector<Sphere> spheres;
    std::vector<Rect> rects;
    Buffer<Triangle> triangles;  // after build(): indexed by prim, so a leaf's triangles are its prims' slots
    Buffer<Prim> prims;  // reordered by the build
    Buffer<BvhNode> nodes;
    // Before build(), a triangle prim's index may instead be a face of this indexed mesh (validated by the
    // caller, alive until build() returns): the build gathers the triangles from it once, in leaf order,
    // with no copy in the prims' order first (on a million triangles, 72 MB of fresh memory).
    struct Mesh {
        const double* vertices = nullptr;  // x, y, z each
        const int32_t* faces = nullptr;    // three vertex indices each
        size_t n_faces = 0;
    } mesh;

    // On `threads` threads (0: every hardware thread); the same tree, node for node, on any number.
    // Traversal is in packet.cpp: rays are always traced in packets.
    void build(unsigned threads = 0);
    double sah_cost() const;  // the tree's surface-area cost (inner nodes 1, primitives 1), for the bench
    uint64_t digest() const;  // a hash of the nodes and of the prims' order, for the tests
    Aabb bounds(const Prim& p) const;  // padded by a few ulps (bvh.cpp)
    // Triangle i as the traversal stores it: from triangles, or (before build) from the indexed mesh.
    Triangle triangle(uint32_t i) const {
        if (!mesh.faces) return triangles[i];
        const int32_t* f = mesh.faces + 3 * static_cast<size_t>(i);
        const Vec3 a = vertex(f[0]);
        return Triangle{a, vertex(f[1]) - a, vertex(f[2]) - a};
    }
    Vec3 vertex(int32_t k) const {
        const double* v = mesh.vertices + 3 * static_cast<size_t>(k);
        return {v[0], v[1], v[2]};
    }
    // The unit normal of triangle i, made when a hit is shaded: storing one per triangle cost the build
    // 24 bytes of fresh memory per triangle, more than computing it per shaded packet costs the render.
    Vec3 triangle_normal(uint32_t i) const { return normalize(cross(triangles[i].e1, triangles[i].e2)); }
};

}  // namespace wt
