// A bounding volume hierarchy over all primitives (spheres, rectangles, triangles), built with the
// binned surface-area heuristic and flattened depth-first for traversal.
#pragma once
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

struct PrimRef {  // what the build sorts: a primitive's box, its centre and its index
    Aabb box;
    Vec3 c;
    uint32_t id;
};

struct BuildOut {  // a subtree under construction: its nodes (depth-first) and its prims in leaf order
    std::vector<BvhNode> nodes;
    std::vector<Prim> prims;
};

class Bvh {
public:
    std::vector<Sphere> spheres;
    std::vector<Rect> rects;
    std::vector<Triangle> triangles;  // after build(): indexed by prim, so a leaf's triangles are
    std::vector<Vec3> triangle_normals;  // its prims' slots (unit normals: shading needs one per hit)
    std::vector<Prim> prims;  // reordered by the build
    std::vector<BvhNode> nodes;

    void build();  // traversal is in packet.cpp: rays are always traced in packets
    double sah_cost() const;  // the tree's surface-area cost (inner nodes 1, primitives 1), for the bench
    Aabb bounds(const Prim& p) const;

private:
    uint32_t build_rec(std::vector<PrimRef>& refs, uint32_t begin, uint32_t end, BuildOut& out, int depth, int par);
    uint32_t build_children(std::vector<PrimRef>& refs, uint32_t begin, uint32_t mid, uint32_t end, BuildOut& out,
                            int depth, int par);
};

}  // namespace wt
