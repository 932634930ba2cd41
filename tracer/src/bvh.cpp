#include "bvh.h"

#include <algorithm>
#include <array>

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
    std::vector<uint32_t> ids(n);
    std::vector<Aabb> boxes(n);
    std::vector<Vec3> cents(n);
    for (uint32_t i = 0; i < n; ++i) {
        ids[i] = i;
        boxes[i] = bounds(prims[i]);
        cents[i] = boxes[i].centre();
    }
    nodes.clear();
    nodes.reserve(n ? 2 * n : 1);
    std::vector<Prim> ordered;
    ordered.reserve(n);
    if (n == 0) {
        nodes.push_back(BvhNode{});
        nodes.back().count = 0;
        nodes.back().set_box(Aabb{});  // empty: no ray enters it
    } else {
        build_rec(ids, boxes, cents, 0, n, ordered, 0);
    }
    prims.swap(ordered);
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

uint32_t Bvh::build_rec(std::vector<uint32_t>& ids, std::vector<Aabb>& boxes, std::vector<Vec3>& cents,
                        uint32_t begin, uint32_t end, std::vector<Prim>& out, int depth) {
    constexpr int kBins = 16;
    constexpr uint32_t kLeafMax = 4;
    const uint32_t node_index = static_cast<uint32_t>(nodes.size());
    nodes.push_back(BvhNode{});
    nodes.back().count = 0;
    Aabb box, cbox;
    for (uint32_t i = begin; i < end; ++i) {
        box.grow(boxes[ids[i]]);
        cbox.grow(cents[ids[i]]);
    }
    nodes[node_index].set_box(box);
    const uint32_t count = end - begin;

    auto make_leaf = [&]() {
        nodes[node_index].first = static_cast<uint32_t>(out.size());
        nodes[node_index].count = static_cast<uint16_t>(count);
        bool only = true;
        for (uint32_t i = begin; i < end; ++i) {
            out.push_back(prims[ids[i]]);
            only = only && out.back().kind == PrimKind::Triangle;
        }
        nodes[node_index].triangles_only = only;
        return node_index;
    };
    if (count <= 1) return make_leaf();
    if (depth >= kMedianDepth) {  // a degenerate input: split at the median of the widest centroid axis
        Vec3 e = cbox.hi - cbox.lo;
        const int axis = e.x >= e.y && e.x >= e.z ? 0 : (e.y >= e.z ? 1 : 2);
        const uint32_t mid = begin + count / 2;
        std::nth_element(ids.begin() + begin, ids.begin() + mid, ids.begin() + end,
                         [&](uint32_t a, uint32_t b) { return cents[a][axis] < cents[b][axis]; });
        build_rec(ids, boxes, cents, begin, mid, out, depth + 1);
        nodes[node_index].first = build_rec(ids, boxes, cents, mid, end, out, depth + 1);
        nodes[node_index].count = 0;
        nodes[node_index].axis = static_cast<uint8_t>(axis);
        return node_index;
    }

    // Binned SAH over the centroid bounds, all three axes.
    double best_cost = std::numeric_limits<double>::infinity();
    int best_axis = -1, best_split = 0;
    for (int axis = 0; axis < 3; ++axis) {
        double lo = cbox.lo[axis], ext = cbox.hi[axis] - lo;
        if (!(ext > 0)) continue;
        std::array<Aabb, kBins> bin_box{};
        std::array<uint32_t, kBins> bin_n{};
        for (uint32_t i = begin; i < end; ++i) {
            int b = std::min(kBins - 1, static_cast<int>((cents[ids[i]][axis] - lo) / ext * kBins));
            bin_n[b]++;
            bin_box[b].grow(boxes[ids[i]]);
        }
        std::array<double, kBins> right_area{};
        std::array<uint32_t, kBins> right_n{};
        Aabb acc;
        uint32_t accn = 0;
        for (int b = kBins - 1; b > 0; --b) {
            acc.grow(bin_box[b]);
            accn += bin_n[b];
            right_area[b] = acc.area();
            right_n[b] = accn;
        }
        Aabb left;
        uint32_t leftn = 0;
        for (int s = 1; s < kBins; ++s) {
            left.grow(bin_box[s - 1]);
            leftn += bin_n[s - 1];
            if (leftn == 0 || right_n[s] == 0) continue;
            double cost = left.area() * leftn + right_area[s] * right_n[s];
            if (cost < best_cost) { best_cost = cost; best_axis = axis; best_split = s; }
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
        double lo = cbox.lo[best_axis], ext = cbox.hi[best_axis] - lo;
        auto it = std::partition(ids.begin() + begin, ids.begin() + end, [&](uint32_t id) {
            int b = std::min(kBins - 1, static_cast<int>((cents[id][best_axis] - lo) / ext * kBins));
            return b < best_split;
        });
        mid = static_cast<uint32_t>(it - ids.begin());
    } else {  // all centroids coincide: split the list in half
        mid = begin + count / 2;
        best_axis = 0;
    }
    if (mid == begin || mid == end) mid = begin + count / 2;
    build_rec(ids, boxes, cents, begin, mid, out, depth + 1);
    uint32_t second = build_rec(ids, boxes, cents, mid, end, out, depth + 1);
    nodes[node_index].first = second;
    nodes[node_index].count = 0;
    nodes[node_index].axis = static_cast<uint8_t>(best_axis);
    return node_index;
}

}  // namespace wt
