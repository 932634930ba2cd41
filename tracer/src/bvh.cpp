#include "bvh.h"

#include <algorithm>
#include <array>
#include <thread>

namespace wt {

namespace {
float round_down(double x) {
    float f = static_cast<float>(x);
    return static_cast<double>(f) > x ? std::nextafter(f, -std::numeric_limits<float>::infinity()) : f;
}
float round_up(double x) {
    float f = static_cast<float>(x);
    return static_cast<double>(f) < x ? std::nextafter(f, std::numeric_limits<float>::infinity()) : f;
}
}  // namespace

void BvhNode::set_box(const Aabb& b) {
    for (int i = 0; i < 3; ++i) {
        lo[i] = round_down(b.lo[i]);  // -inf and +inf of an empty box stay infinite
        hi[i] = round_up(b.hi[i]);
    }
}

Aabb Bvh::bounds(const Prim& p) const {
    Aabb b;
    switch (p.kind) {
        case PrimKind::Sphere: {
            const Sphere& s = spheres[p.index];
            b.grow(s.c - Vec3(s.r, s.r, s.r));
            b.grow(s.c + Vec3(s.r, s.r, s.r));
            break;
        }
        case PrimKind::Rect: {
            const Rect& r = rects[p.index];
            for (int i = 0; i < 4; ++i)
                b.grow(r.c + r.u * ((i & 1) ? r.hu : -r.hu) + r.v * ((i & 2) ? r.hv : -r.hv));
            break;
        }
        case PrimKind::Triangle: {
            const Triangle& t = triangles[p.index];
            b.grow(t.v0); b.grow(t.v0 + t.e1); b.grow(t.v0 + t.e2);
            break;
        }
    }
    // Pad by a few ulps of the coordinates so that slab tests are conservative.
    Vec3 pad = vmax(vmax(b.lo * -1.0, b.lo), vmax(b.hi * -1.0, b.hi)) * 1e-12;
    b.lo = b.lo - pad;
    b.hi = b.hi + pad;
    return b;
}

void Bvh::build() {
    triangle_normals.resize(triangles.size());
    for (size_t i = 0; i < triangles.size(); ++i)
        triangle_normals[i] = normalize(cross(triangles[i].e1, triangles[i].e2));
    const uint32_t n = static_cast<uint32_t>(prims.size());
    // The build partitions these records themselves (not indices into arrays of boxes), so every pass
    // reads memory in order: on a million triangles the indirection was a cache miss per primitive.
    std::vector<PrimRef> refs(n);
    for (uint32_t i = 0; i < n; ++i) {
        refs[i].box = bounds(prims[i]);
        refs[i].c = refs[i].box.centre();
        refs[i].id = i;
    }
    BuildOut out;
    out.nodes.reserve(n ? 2 * n : 1);
    out.prims.reserve(n);
    if (n == 0) {
        out.nodes.push_back(BvhNode{});
        out.nodes.back().count = 0;
        out.nodes.back().set_box(Aabb{});  // empty: no ray enters it
    } else {
        const unsigned hw = std::max(1u, std::thread::hardware_concurrency());
        int par = 0;  // levels whose second subtree is built on a thread of its own: about 2 per core
        while ((1u << par) < 2 * hw && par < 6) ++par;
        build_rec(refs, 0, n, out, 0, par);
    }
    nodes.swap(out.nodes);
    prims.swap(out.prims);
    // Store the triangles at their prims' indices (leaf order; the slots of other prims stay unused), so
    // that a leaf's triangles are neighbours in memory and the traversal reads them without going through
    // the prim: on a million-triangle mesh each indirection was one more cache miss per leaf.
    std::vector<Triangle> tris(triangles.empty() ? 0 : prims.size(), Triangle{});
    std::vector<Vec3> normals(tris.size(), Vec3{0, 0, 1});
    for (uint32_t i = 0; i < prims.size(); ++i) {
        Prim& p = prims[i];
        if (p.kind != PrimKind::Triangle) continue;
        tris[i] = triangles[p.index];
        normals[i] = triangle_normals[p.index];
        p.index = i;
    }
    triangles.swap(tris);
    triangle_normals.swap(normals);
}

// Appends the subtree ``sub`` (built on its own, indices local to it) after ``out``'s nodes and prims.
static void append_subtree(BuildOut& out, const BuildOut& sub) {
    const uint32_t node_offset = static_cast<uint32_t>(out.nodes.size());
    const uint32_t prim_offset = static_cast<uint32_t>(out.prims.size());
    for (BvhNode nd : sub.nodes) {
        nd.first += nd.count ? prim_offset : node_offset;
        out.nodes.push_back(nd);
    }
    out.prims.insert(out.prims.end(), sub.prims.begin(), sub.prims.end());
}

// Builds the two children of a node: the first here, the second on another thread while ``par`` > 0 and
// the node is large (a subtree is built into its own buffers and appended: the same depth-first layout,
// so the same tree as a serial build, whatever the number of threads). Returns the second child's index.
uint32_t Bvh::build_children(std::vector<PrimRef>& refs, uint32_t begin, uint32_t mid, uint32_t end, BuildOut& out,
                             int depth, int par) {
    constexpr uint32_t kParallelMin = 4096;
    if (par > 0 && end - begin >= kParallelMin) {
        BuildOut right;
        right.nodes.reserve(2 * (end - mid));
        right.prims.reserve(end - mid);
        std::thread worker([&] { build_rec(refs, mid, end, right, depth + 1, par - 1); });
        build_rec(refs, begin, mid, out, depth + 1, par - 1);
        worker.join();
        const uint32_t second = static_cast<uint32_t>(out.nodes.size());
        append_subtree(out, right);
        return second;
    }
    build_rec(refs, begin, mid, out, depth + 1, 0);
    return build_rec(refs, mid, end, out, depth + 1, 0);
}

uint32_t Bvh::build_rec(std::vector<PrimRef>& refs, uint32_t begin, uint32_t end, BuildOut& out, int depth,
                        int par) {
    constexpr int kBins = 16;
    constexpr uint32_t kLeafMax = 4;
    std::vector<BvhNode>& nodes = out.nodes;
    const uint32_t node_index = static_cast<uint32_t>(nodes.size());
    nodes.push_back(BvhNode{});
    nodes.back().count = 0;
    Aabb box, cbox;
    for (uint32_t i = begin; i < end; ++i) {
        box.grow(refs[i].box);
        cbox.grow(refs[i].c);
    }
    nodes[node_index].set_box(box);
    const uint32_t count = end - begin;

    auto make_leaf = [&]() {
        nodes[node_index].first = static_cast<uint32_t>(out.prims.size());
        nodes[node_index].count = static_cast<uint16_t>(count);
        bool only = true;
        for (uint32_t i = begin; i < end; ++i) {
            out.prims.push_back(prims[refs[i].id]);
            only = only && out.prims.back().kind == PrimKind::Triangle;
        }
        nodes[node_index].triangles_only = only;
        return node_index;
    };
    if (count <= 1) return make_leaf();
    if (depth >= kMedianDepth) {  // a degenerate input: split at the median of the widest centroid axis
        Vec3 e = cbox.hi - cbox.lo;
        const int axis = e.x >= e.y && e.x >= e.z ? 0 : (e.y >= e.z ? 1 : 2);
        const uint32_t mid = begin + count / 2;
        std::nth_element(refs.begin() + begin, refs.begin() + mid, refs.begin() + end,
                         [&](const PrimRef& a, const PrimRef& b) { return a.c[axis] < b.c[axis]; });
        const uint32_t second = build_children(refs, begin, mid, end, out, depth, par);
        nodes[node_index].first = second;
        nodes[node_index].count = 0;
        nodes[node_index].axis = static_cast<uint8_t>(axis);
        return node_index;
    }

    // Binned SAH over the centroid bounds, all three axes binned in one pass over the primitives.
    double lo3[3], ext3[3];
    bool ok3[3];
    for (int axis = 0; axis < 3; ++axis) {
        lo3[axis] = cbox.lo[axis];
        ext3[axis] = cbox.hi[axis] - lo3[axis];
        ok3[axis] = ext3[axis] > 0;
    }
    std::array<std::array<Aabb, kBins>, 3> bin_box{};
    std::array<std::array<uint32_t, kBins>, 3> bin_n{};
    for (uint32_t i = begin; i < end; ++i) {
        const Aabb& b = refs[i].box;
        for (int axis = 0; axis < 3; ++axis) {
            if (!ok3[axis]) continue;
            const int k = std::min(kBins - 1, static_cast<int>((refs[i].c[axis] - lo3[axis]) / ext3[axis] * kBins));
            bin_n[axis][k]++;
            bin_box[axis][k].grow(b);
        }
    }
    double best_cost = std::numeric_limits<double>::infinity();
    int best_axis = -1, best_split = 0;
    for (int axis = 0; axis < 3; ++axis) {
        if (!ok3[axis]) continue;
        std::array<double, kBins> right_area{};
        std::array<uint32_t, kBins> right_n{};
        Aabb acc;
        uint32_t accn = 0;
        for (int b = kBins - 1; b > 0; --b) {
            acc.grow(bin_box[axis][b]);
            accn += bin_n[axis][b];
            right_area[b] = acc.area();
            right_n[b] = accn;
        }
        Aabb left;
        uint32_t leftn = 0;
        for (int sp = 1; sp < kBins; ++sp) {
            left.grow(bin_box[axis][sp - 1]);
            leftn += bin_n[axis][sp - 1];
            if (leftn == 0 || right_n[sp] == 0) continue;
            double cost = left.area() * leftn + right_area[sp] * right_n[sp];
            if (cost < best_cost) { best_cost = cost; best_axis = axis; best_split = sp; }
        }
    }
    // Traversal cost 1 against one intersection per primitive: small nodes stop when a split does not pay.
    const double leaf_cost = box.area() * count;
    if (best_axis < 0) {
        if (count <= 16) return make_leaf();  // coincident centroids: a small leaf, else halve the list
    } else if (count <= kLeafMax && best_cost + box.area() >= leaf_cost) {
        return make_leaf();
    }
    uint32_t mid;
    if (best_axis >= 0) {
        double lo = lo3[best_axis], ext = ext3[best_axis];
        auto it = std::partition(refs.begin() + begin, refs.begin() + end, [&](const PrimRef& r) {
            int b = std::min(kBins - 1, static_cast<int>((r.c[best_axis] - lo) / ext * kBins));
            return b < best_split;
        });
        mid = static_cast<uint32_t>(it - refs.begin());
    } else {  // all centroids coincide: split the list in half
        mid = begin + count / 2;
        best_axis = 0;
    }
    if (mid == begin || mid == end) mid = begin + count / 2;
    const uint32_t second = build_children(refs, begin, mid, end, out, depth, par);
    nodes[node_index].first = second;
    nodes[node_index].count = 0;
    nodes[node_index].axis = static_cast<uint8_t>(best_axis);
    return node_index;
}

double Bvh::sah_cost() const {
    // Expected cost of a random ray through the root: 1 per inner node and 1 per primitive of each leaf,
    // weighted by the area of the node relative to the root's.
    auto area = [](const BvhNode& n) {
        const double x = double(n.hi[0]) - n.lo[0], y = double(n.hi[1]) - n.lo[1], z = double(n.hi[2]) - n.lo[2];
        return x < 0 ? 0.0 : 2 * (x * y + y * z + z * x);
    };
    const double root = area(nodes[0]);
    if (!(root > 0)) return 0;
    double cost = 0;
    for (const BvhNode& n : nodes) cost += area(n) / root * (n.count ? n.count : 1.0);
    return cost;
}

}  // namespace wt
