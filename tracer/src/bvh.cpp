#include "bvh.h"

#include <algorithm>
#include <array>
#include <atomic>
#include <condition_variable>
#include <cstring>
#include <deque>
#include <memory>
#include <mutex>
#include <thread>

#include "threads.h"

namespace wt {

namespace {
// The float next to f towards -inf (down) or +inf (up), for finite f: what std::nextafter gives, inline
// (the build rounds six coordinates per primitive this way; the library call showed in its profile).
inline float step_float(float f, bool up) {
    if (f == 0.0f) return up ? std::numeric_limits<float>::denorm_min() : -std::numeric_limits<float>::denorm_min();
    uint32_t b;
    std::memcpy(&b, &f, 4);
    b += ((f > 0.0f) == up) ? 1 : uint32_t(-1);  // away from zero, or towards it
    std::memcpy(&f, &b, 4);
    return f;
}
float round_down(double x) {
    float f = static_cast<float>(x);
    return static_cast<double>(f) > x ? step_float(f, false) : f;  // an infinite f is never above x
}
float round_up(double x) {
    float f = static_cast<float>(x);
    return static_cast<double>(f) < x ? step_float(f, true) : f;
}

// Four floats (GCC vector extensions: SSE on x86, NEON elsewhere); lanes 0-2 are x, y, z.
typedef float F4 __attribute__((vector_size(16)));
typedef int32_t I4 __attribute__((vector_size(16)));
inline F4 min4(F4 a, F4 b) { return a < b ? a : b; }
inline F4 max4(F4 a, F4 b) { return a > b ? a : b; }
constexpr float kFInf = std::numeric_limits<float>::infinity();

struct Box4 {  // a float box being grown (lane 3 is not used)
    F4 lo = {kFInf, kFInf, kFInf, kFInf}, hi = {-kFInf, -kFInf, -kFInf, -kFInf};
    void grow(F4 l, F4 h) { lo = min4(lo, l); hi = max4(hi, h); }
    void grow(const Box4& b) { grow(b.lo, b.hi); }
    double area() const {
        const double x = double(hi[0]) - lo[0], y = double(hi[1]) - lo[1], z = double(hi[2]) - lo[2];
        return x < 0 ? 0.0 : 2 * (x * y + y * z + z * x);
    }
};

// What the build sorts: a primitive's box in single precision, rounded outwards from its padded double box,
// and its index. A node's box is the union of its records' boxes: the same float box as the double union
// rounded outwards (rounding is monotone). 32 bytes: the partition moves whole records.
struct alignas(32) PrimRef {
    F4 lo;  // lane 3: the primitive's index (bits)
    F4 hi;
    uint32_t id() const { uint32_t i; std::memcpy(&i, reinterpret_cast<const char*>(&lo) + 12, 4); return i; }
};

constexpr int kBins = 32;          // bins per axis of a large node (half as many below kFineMin records)
constexpr uint32_t kFineMin = 128;
constexpr uint32_t kSampleMin = 131072, kSampleStride = 16;  // binned from a sample (best_split)

// A bin's box. With AVX it is one vector of eight floats, the low corner and the negated high corner: one
// min grows both (-min(-a, -b) is max(a, b) exactly, ties and signed zeros included), so that a record
// grows a bin on each axis with one load, one min and one store instead of two of each. Without AVX the
// corners stay apart: the wide vector emulated on 16-byte registers made that build 1.5x slower.
#if defined(__AVX__)
typedef float F8 __attribute__((vector_size(32)));
struct BinBox {
    F8 v;  // [lo, -hi]
    static BinBox empty() { return {F8{kFInf, kFInf, kFInf, kFInf, kFInf, kFInf, kFInf, kFInf}}; }
    static BinBox of(const PrimRef& r) { return {__builtin_shufflevector(r.lo, -r.hi, 0, 1, 2, 3, 4, 5, 6, 7)}; }
    void grow(const BinBox& b) { v = v < b.v ? v : b.v; }
    F4 lo() const { return __builtin_shufflevector(v, v, 0, 1, 2, 3); }
    F4 hi() const { return -__builtin_shufflevector(v, v, 4, 5, 6, 7); }
};
#else
struct BinBox {
    F4 l, h;
    static BinBox empty() { return {F4{kFInf, kFInf, kFInf, kFInf}, F4{-kFInf, -kFInf, -kFInf, -kFInf}}; }
    static BinBox of(const PrimRef& r) { return {r.lo, r.hi}; }
    void grow(const BinBox& b) { l = min4(l, b.l); h = max4(h, b.h); }
    F4 lo() const { return l; }
    F4 hi() const { return h; }
};
#endif

struct Bins {  // per axis and bin: the box of the records in it and their count; only [0, nb) is cleared
    BinBox box[3][kBins];
    uint32_t n[3][kBins];
    unsigned used[3];  // the non-empty bins of each axis, as bits
    void clear(int nb) {
        for (int a = 0; a < 3; ++a) {
            for (int b = 0; b < nb; ++b) {
                box[a][b] = BinBox::empty();
                n[a][b] = 0;
            }
            used[a] = 0;
        }
    }
    void add(const BinBox& rb, I4 k) {  // rb: the record's own box (BinBox::of)
        for (int a = 0; a < 3; ++a) {
            box[a][k[a]].grow(rb);
            n[a][k[a]]++;
            used[a] |= 1u << k[a];
        }
    }
    void merge(const Bins& o, int nb) {
        for (int a = 0; a < 3; ++a) {
            for (int b = 0; b < nb; ++b) {
                box[a][b].grow(o.box[a][b]);
                n[a][b] += o.n[a][b];
            }
            used[a] |= o.used[a];
        }
    }
};

struct Split {  // a node's best binned split: its cost, axis and first right bin, and the binning used
    double cost = std::numeric_limits<double>::infinity();
    int axis = -1, split = 0;  // axis -1: no split found
    F4 clo, scale;
    I4 top;
    I4 bin_of(const PrimRef& r) const {
        const I4 zero = {0, 0, 0, 0};
        I4 k = __builtin_convertvector((r.lo + r.hi - clo) * scale, I4);
        k = k < zero ? zero : k;
        return k > top ? top : k;
    }
};

// A subtree under construction: its nodes, depth-first, less the second subtrees handed to other tasks.
// Such a subtree (links) goes in before local node `at` (just after the first subtree of `node`), and
// becomes `node`'s second child when the tasks are put together (Builder::assemble).
struct Link {
    uint32_t node, at, task;
};
struct BuildOut {
    Buffer<BvhNode> nodes;
    std::vector<Link> links;  // in the order made: for one `at`, the deeper node's first
};

constexpr uint32_t kLeafMax = 4;
// A scene of at most kSmallScene primitives gets leaves of one primitive. The SAH's costs (a box test as
// dear as a primitive's) were measured on meshes of thousands of triangles, whose trees span megabytes and
// whose box tests mispredict; a tree of a few nodes stays in the cache and its branches repeat, so a box
// test costs a fraction of a rectangle's or a sphere's. Measured side by side (reports/ab.py): 9 % faster on
// cornell_box, 4 % on glass_prism, 2.5 % on facing_mirrors, the same images; level on grids of 10 to 1000
// spheres and 2 % slower on a knot of 1000 triangles, hence the bound.
constexpr uint32_t kSmallScene = 16;
constexpr uint32_t kTaskMin = 256;  // smaller subtrees are built by the task that reaches them
constexpr uint32_t kParallelMin = 4096;  // a smaller scene is built on the calling thread alone

// Runs f(k, lo, hi) over [0, n) in at most ``parts`` about equal chunks k, on as many threads (this one
// included).
template <class F>
void parallel_for(uint32_t n, unsigned parts, uint32_t min_chunk, const F& f) {
    parts = static_cast<unsigned>(std::min<uint64_t>(parts, std::max<uint32_t>(1, n / min_chunk)));
    on_threads(static_cast<int>(parts), [&](int t) {
        const unsigned k = static_cast<unsigned>(t);
        f(k, uint32_t(uint64_t(n) * k / parts), uint32_t(uint64_t(n) * (k + 1) / parts));
    });
}

// The binned-SAH builder. Each call knows its range's box and centroid box (the parent's partition
// gathered them), so a node costs one binning pass and one partition pass over its records.
class Builder {
public:
    Builder(const Buffer<Prim>& prims, Buffer<PrimRef>& refs, bool all_triangles)
        : prims_(prims), refs_(refs), all_triangles_(all_triangles),
          leaf_max_(prims.size() <= kSmallScene ? 1 : kLeafMax) {}

    // The whole tree over [0, n), built by `threads` threads, into nodes in depth-first order.
    void run(uint32_t n, const Box4& box, const Box4& cbox, unsigned threads, Buffer<BvhNode>& nodes);

private:
    const Buffer<Prim>& prims_;
    Buffer<PrimRef>& refs_;
    bool all_triangles_;
    uint32_t leaf_max_;  // the most primitives a leaf chosen by the SAH holds

    // Twice a record's centre: binning only compares centres with each other.
    static F4 centre2(const PrimRef& r) { return r.lo + r.hi; }
    void bounds(uint32_t begin, uint32_t end, Box4& box, Box4& cbox) const {
        for (uint32_t i = begin; i < end; ++i) {
            box.grow(refs_[i].lo, refs_[i].hi);
            const F4 c = centre2(refs_[i]);
            cbox.grow(c, c);
        }
    }
    // A leaf's prims are its records' [begin, end): the records end in leaf order (each node's children
    // split its range), so Bvh::build gathers the prims in that order afterwards, on every thread.
    uint32_t leaf(uint32_t begin, uint32_t end, BuildOut& out, uint32_t node_index) const {
        BvhNode& nd = out.nodes[node_index];
        nd.first = begin;
        nd.count = static_cast<uint16_t>(end - begin);
        bool only = true;
        if (!all_triangles_)
            for (uint32_t i = begin; i < end; ++i) only = only && prims_[refs_[i].id()].kind == PrimKind::Triangle;
        nd.triangles_only = only;
        return node_index;
    }
    uint32_t build(uint32_t begin, uint32_t end, const Box4& box, const Box4& cbox, BuildOut& out, int depth);
    uint32_t children(uint32_t begin, uint32_t mid, uint32_t end, const Box4 (&box)[2], const Box4 (&cbox)[2],
                      BuildOut& out, int depth, uint32_t node_index);
    Split best_split(uint32_t begin, uint32_t end, const Box4& cbox) const;

    // Tasks: subtrees built by whichever thread is free (the first the root). A task's second subtrees
    // become tasks of their own while fewer are waiting than there are threads, so that a thread that
    // finishes early finds work instead of waiting for the other's larger half.
    struct Task {
        uint32_t begin, end;
        Box4 box, cbox;
        int depth;
        BuildOut out;
    };
    std::vector<std::unique_ptr<Task>> tasks_;
    std::deque<uint32_t> waiting_;  // oldest (largest) first
    std::mutex m_;
    std::condition_variable cv_;
    unsigned threads_ = 1, busy_ = 0;
    uint32_t new_task(uint32_t begin, uint32_t end, const Box4& box, const Box4& cbox, int depth);
    void work();
    void assemble(Buffer<BvhNode>& nodes);
};

uint32_t Builder::new_task(uint32_t begin, uint32_t end, const Box4& box, const Box4& cbox, int depth) {
    auto t = std::make_unique<Task>();
    t->begin = begin; t->end = end; t->box = box; t->cbox = cbox; t->depth = depth;
    t->out.nodes.reserve(2 * size_t(end - begin));
    std::lock_guard<std::mutex> l(m_);
    const uint32_t id = static_cast<uint32_t>(tasks_.size());
    tasks_.push_back(std::move(t));
    waiting_.push_back(id);
    cv_.notify_one();
    return id;
}

// A thread's loop: the next waiting task, until none waits and none is being built (a task being built may
// still make new ones).
void Builder::work() {
    for (;;) {
        Task* t;
        {
            std::unique_lock<std::mutex> l(m_);
            cv_.wait(l, [&] { return !waiting_.empty() || busy_ == 0; });
            if (waiting_.empty()) return;
            t = tasks_[waiting_.front()].get();
            waiting_.pop_front();
            ++busy_;
        }
        build(t->begin, t->end, t->box, t->cbox, t->out, t->depth);
        std::lock_guard<std::mutex> l(m_);
        if (--busy_ == 0 && waiting_.empty()) cv_.notify_all();
    }
}

// The tasks' nodes put together in depth-first order, each linked subtree just after the first subtree of
// its node: the layout a serial build makes, whoever built which part. Where each task's subtree starts
// and how far its own nodes move (by the linked subtrees before them) comes first, from the sizes; then
// the nodes are copied over, on all threads.
void Builder::assemble(Buffer<BvhNode>& nodes) {
    const size_t nt = tasks_.size();
    // A task's links are tasks made while it was built, after it: sizes from the last, starts from the first.
    std::vector<size_t> size(nt), start(nt);
    std::vector<std::vector<size_t>> before(nt);  // before[t][k]: nodes of t's first k linked subtrees
    for (size_t t = nt; t-- > 0;) {
        size[t] = tasks_[t]->out.nodes.size();
        for (const Link& l : tasks_[t]->out.links) size[t] += size[l.task];
    }
    start[0] = 0;
    for (size_t t = 0; t < nt; ++t) {
        const std::vector<Link>& links = tasks_[t]->out.links;
        before[t].assign(links.size() + 1, 0);
        for (size_t k = 0; k < links.size(); ++k) {
            start[links[k].task] = start[t] + links[k].at + before[t][k];
            before[t][k + 1] = before[t][k] + size[links[k].task];
        }
    }
    nodes.resize(size[0]);
    constexpr uint32_t kChunk = 8192;
    std::vector<std::array<uint32_t, 3>> chunks;  // task, first and end local node
    for (size_t t = 0; t < nt; ++t)
        for (uint32_t a = 0, n = static_cast<uint32_t>(tasks_[t]->out.nodes.size()); a < n; a += kChunk)
            chunks.push_back({static_cast<uint32_t>(t), a, std::min(n, a + kChunk)});
    std::atomic<size_t> next{0};
    on_threads(static_cast<int>(threads_), [&](int) {
        for (size_t c; (c = next.fetch_add(1)) < chunks.size();) {
            const uint32_t t = chunks[c][0];
            const BuildOut& out = tasks_[t]->out;
            const std::vector<Link>& links = out.links;
            // Where local node i lands: after the linked subtrees that go in before it (at <= i).
            auto pos = [&](uint32_t i) {
                const size_t k = std::upper_bound(links.begin(), links.end(), i,
                                                  [](uint32_t v, const Link& l) { return v < l.at; }) - links.begin();
                return start[t] + i + before[t][k];
            };
            for (uint32_t i = chunks[c][1]; i < chunks[c][2]; ++i) {
                BvhNode nd = out.nodes[i];
                if (nd.count == 0) {
                    if (nd.first != 0) {
                        nd.first = static_cast<uint32_t>(pos(nd.first));
                    } else {  // a linked node (a second child is never at 0)
                        for (const Link& l : links)
                            if (l.node == i) nd.first = static_cast<uint32_t>(start[l.task]);
                    }
                }
                nodes[pos(i)] = nd;
            }
        }
    });
}

void Builder::run(uint32_t n, const Box4& box, const Box4& cbox, unsigned threads, Buffer<BvhNode>& nodes) {
    threads_ = std::max(1u, threads);
    new_task(0, n, box, cbox, 0);
    on_threads(static_cast<int>(threads_), [&](int) { work(); });
    if (tasks_.size() == 1) nodes.swap(tasks_[0]->out.nodes);  // built by one task: already in place
    else assemble(nodes);
}

// Builds the two children of a node (node_index in out): the first here, the second too, or as a task of
// its own when it is large and fewer tasks wait than there are threads. Returns the second child's
// index in out (0 for a task: assemble links it).
uint32_t Builder::children(uint32_t begin, uint32_t mid, uint32_t end, const Box4 (&box)[2], const Box4 (&cbox)[2],
                           BuildOut& out, int depth, uint32_t node_index) {
    bool task = false;
    if (threads_ > 1 && end - mid >= kTaskMin) {
        std::lock_guard<std::mutex> l(m_);
        task = waiting_.size() < threads_;
    }
    if (task) {
        const uint32_t id = new_task(mid, end, box[1], cbox[1], depth + 1);
        build(begin, mid, box[0], cbox[0], out, depth + 1);
        out.links.push_back(Link{node_index, static_cast<uint32_t>(out.nodes.size()), id});
        return 0;
    }
    build(begin, mid, box[0], cbox[0], out, depth + 1);
    return build(mid, end, box[1], cbox[1], out, depth + 1);
}

// Binned SAH over the centroid box, the three axes binned together: the best split of [begin, end). Not
// inlined, so that the recursion's frames do not hold the bins (8 KB a level, up to kMaxBvhDepth levels).
__attribute__((noinline)) Split Builder::best_split(uint32_t begin, uint32_t end, const Box4& cbox) const {
    const uint32_t count = end - begin;
    const F4 ext = cbox.hi - cbox.lo;
    // A record's bin on each axis is one vector expression (Split::bin_of), evaluated the same way by the
    // binning and by the partition.
    // 32 bins where a node is large, 16 below: the finer bins find better splits (SAH cost 59.87 against
    // 60.37 on the bench's 100k-triangle knot); small nodes fill few bins either way and pay per bin.
    const int nb = count >= kFineMin ? kBins : kBins / 2;
    bool ok[3];
    F4 scale;
    for (int a = 0; a < 3; ++a) {
        ok[a] = ext[a] > 0;
        scale[a] = ok[a] ? nb * (1 - 1.0f / (1 << 20)) / ext[a] : 0.0f;
    }
    scale[3] = 0;
    Split out;
    out.clo = cbox.lo;
    out.scale = scale;
    out.top = I4{nb - 1, nb - 1, nb - 1, nb - 1};
    auto bin_of = [&](const PrimRef& r) { return out.bin_of(r); };
    if (count == 2) {
        // The binned sweep's own result without the bins (over 40 % of the calls on the bench's knots): two
        // records fill one bin on an axis or two, so an axis has no candidate split or one, and each costs
        // the sum of the two records' areas (counts of 1, so fused or not the same sum), the same on every
        // axis: the sweep keeps the first axis's.
        const PrimRef &r0 = refs_[begin], &r1 = refs_[begin + 1];
        const I4 k0 = bin_of(r0), k1 = bin_of(r1);
        Box4 b0, b1;
        b0.grow(r0.lo, r0.hi);
        b1.grow(r1.lo, r1.hi);
        const double cost = b0.area() + b1.area();
        for (int axis = 0; axis < 3; ++axis) {
            if (!ok[axis] || k0[axis] == k1[axis]) continue;
            if (cost < out.cost) { out.cost = cost; out.axis = axis; out.split = std::min(k0[axis], k1[axis]) + 1; }
            break;
        }
        return out;
    }
    Bins bins, bins2;
    bins.clear(nb);
    uint32_t i0 = begin;
    // A node of kSampleMin records or more bins every kSampleStride-th only (8192 records at least): those
    // top levels stream the whole record array from memory, and the sample chooses the same splits on the
    // bench's 1M-triangle knot (the same tree, SAH 71.761) in 0.94x the build time (eight alternating
    // processes). The partition and the children's boxes still use every record.
    const uint32_t stride = count >= kSampleMin ? kSampleStride : 1;
    if (count >= 256) {
        // Neighbouring records mostly fall in the same bins: two sets of bins, alternating, halve the
        // chains of updates of one bin (each waits for the last one's store).
        bins2.clear(nb);
        for (; i0 + 2 * stride - 1 < end; i0 += 2 * stride) {
            bins.add(BinBox::of(refs_[i0]), bin_of(refs_[i0]));
            bins2.add(BinBox::of(refs_[i0 + stride]), bin_of(refs_[i0 + stride]));
        }
        bins.merge(bins2, nb);
        if (stride > 1) i0 = end;
    }
    for (; i0 < end; ++i0) bins.add(BinBox::of(refs_[i0]), bin_of(refs_[i0]));
    // The sweep visits the non-empty bins alone (most nodes are small, and a small node fills few of its
    // bins): every split between two consecutive non-empty bins cuts the same records, and the first of
    // them (the one a sweep over all bins would keep) lies just after the left one.
    double& best_cost = out.cost;
    int& best_axis = out.axis;
    int& best_split = out.split;
    for (int axis = 0; axis < 3; ++axis) {
        if (!ok[axis] || __builtin_popcount(bins.used[axis]) < 2) continue;
        int idx[kBins], m = 0;
        for (unsigned bits = bins.used[axis]; bits; bits &= bits - 1) idx[m++] = __builtin_ctz(bits);
        double right_area[kBins];  // right_area[q]: the union of bins idx[q..m)
        uint32_t right_n[kBins];
        Box4 acc;
        uint32_t accn = 0;
        for (int q = m - 1; q > 0; --q) {
            acc.grow(bins.box[axis][idx[q]].lo(), bins.box[axis][idx[q]].hi());
            accn += bins.n[axis][idx[q]];
            right_area[q] = acc.area();
            right_n[q] = accn;
        }
        Box4 left;
        uint32_t leftn = 0;
        for (int q = 1; q < m; ++q) {
            left.grow(bins.box[axis][idx[q - 1]].lo(), bins.box[axis][idx[q - 1]].hi());
            leftn += bins.n[axis][idx[q - 1]];
            const double cost = left.area() * leftn + right_area[q] * right_n[q];
            if (cost < best_cost) { best_cost = cost; best_axis = axis; best_split = idx[q - 1] + 1; }
        }
    }
    return out;
}

uint32_t Builder::build(uint32_t begin, uint32_t end, const Box4& box, const Box4& cbox, BuildOut& out, int depth) {
    const uint32_t node_index = static_cast<uint32_t>(out.nodes.size());
    out.nodes.push_back(BvhNode{});
    {
        BvhNode& nd = out.nodes.back();
        for (int a = 0; a < 3; ++a) { nd.lo[a] = box.lo[a]; nd.hi[a] = box.hi[a]; }
        nd.count = 0;
    }
    const uint32_t count = end - begin;
    if (count <= 1) return leaf(begin, end, out, node_index);

    // The node becomes an inner node over [begin, mid) and [mid, end), whose boxes are b and c.
    auto inner = [&](uint32_t mid, const Box4 (&b)[2], const Box4 (&c)[2], int axis) {
        const uint32_t second = children(begin, mid, end, b, c, out, depth, node_index);
        BvhNode& nd = out.nodes[node_index];
        nd.first = second;
        nd.count = 0;
        nd.axis = static_cast<uint8_t>(axis);
        return node_index;
    };
    auto split_at = [&](uint32_t mid, int axis) {  // a split whose children's boxes are still to gather
        Box4 b[2], c[2];
        bounds(begin, mid, b[0], c[0]);
        bounds(mid, end, b[1], c[1]);
        return inner(mid, b, c, axis);
    };
    const F4 ext = cbox.hi - cbox.lo;
    if (depth >= kMedianDepth) {  // a degenerate input: split at the median of the widest centroid axis
        const int axis = ext[0] >= ext[1] && ext[0] >= ext[2] ? 0 : (ext[1] >= ext[2] ? 1 : 2);
        const uint32_t mid = begin + count / 2;
        std::nth_element(refs_.begin() + begin, refs_.begin() + mid, refs_.begin() + end,
                         [&](const PrimRef& a, const PrimRef& b) { return centre2(a)[axis] < centre2(b)[axis]; });
        return split_at(mid, axis);
    }

    const Split sp = best_split(begin, end, cbox);
    const double best_cost = sp.cost;
    const int best_axis = sp.axis, best_split = sp.split;
    // Traversal cost 1 against one intersection per primitive: small nodes stop when a split does not pay.
    const double leaf_cost = box.area() * count;
    if (best_axis < 0) {
        if (count <= 16) return leaf(begin, end, out, node_index);  // coincident centroids: a small leaf,
        return split_at(begin + count / 2, 0);                      // else halve the list
    }
    if (count <= leaf_max_ && best_cost + box.area() >= leaf_cost) return leaf(begin, end, out, node_index);

    // Partition in place (two cursors), gathering both children's boxes and centroid boxes on the way.
    Box4 cb[2], cc[2];
    uint32_t i = begin, j = end;
    auto left_side = [&](const PrimRef& r) { return sp.bin_of(r)[best_axis] < best_split; };
    while (true) {
        while (i < j && left_side(refs_[i])) {
            cb[0].grow(refs_[i].lo, refs_[i].hi);
            const F4 c = centre2(refs_[i]);
            cc[0].grow(c, c);
            ++i;
        }
        while (i < j && !left_side(refs_[j - 1])) {
            cb[1].grow(refs_[j - 1].lo, refs_[j - 1].hi);
            const F4 c = centre2(refs_[j - 1]);
            cc[1].grow(c, c);
            --j;
        }
        if (i >= j) break;
        std::swap(refs_[i], refs_[j - 1]);  // both now belong where they stand: the loops above take them
    }
    if (i == begin || i == end) return split_at(begin + count / 2, best_axis);
    return inner(i, cb, cc, best_axis);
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
            const Triangle t = triangle(p.index);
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

void Bvh::build(unsigned threads) {
    const uint32_t n = static_cast<uint32_t>(prims.size());
    if (n == 0) {
        nodes.assign(1, BvhNode{});  // one empty leaf (count 0) whose box no ray enters
        nodes[0].set_box(Aabb{});
    } else {
        Buffer<PrimRef> refs(n);
        const unsigned hw = threads ? threads : std::max(1u, std::thread::hardware_concurrency());
        std::vector<std::array<Box4, 2>> part_bounds(hw);  // per chunk: box, centroid box
        parallel_for(n, hw, 16384, [&](unsigned k, uint32_t lo, uint32_t hi) {
            Box4 box, cbox;
            for (uint32_t i = lo; i < hi; ++i) {
                const Aabb b = bounds(prims[i]);
                PrimRef& r = refs[i];
                for (int a = 0; a < 3; ++a) { r.lo[a] = round_down(b.lo[a]); r.hi[a] = round_up(b.hi[a]); }
                std::memcpy(reinterpret_cast<char*>(&r.lo) + 12, &i, 4);
                r.hi[3] = 0;
                box.grow(r.lo, r.hi);
                const F4 c = r.lo + r.hi;
                cbox.grow(c, c);
            }
            part_bounds[k] = {box, cbox};
        });
        Box4 box, cbox;
        for (const auto& pb : part_bounds) { box.grow(pb[0]); cbox.grow(pb[1]); }
        const size_t n_triangles = mesh.faces ? mesh.n_faces : triangles.size();
        const bool all_triangles = n_triangles == n;
        Builder(prims, refs, all_triangles).run(n, box, cbox, n >= kParallelMin ? hw : 1, nodes);
        // The prims in leaf order, and the triangles at their prims' indices (the slots of other prims stay
        // unused), so that a leaf's triangles are neighbours in memory and the traversal reads them without
        // going through the prim: on a million-triangle mesh each indirection was one more cache miss.
        Buffer<Prim> ordered(n);
        Buffer<Triangle> tris(n_triangles == 0 ? 0 : n);
        parallel_for(n, hw, 16384, [&](unsigned, uint32_t lo, uint32_t hi) {
            for (uint32_t i = lo; i < hi; ++i) {
                Prim p = prims[refs[i].id()];
                if (!tris.empty()) {
                    tris[i] = p.kind == PrimKind::Triangle ? triangle(p.index) : Triangle{};
                    if (p.kind == PrimKind::Triangle) p.index = i;
                }
                ordered[i] = p;
            }
        });
        prims.swap(ordered);
        triangles.swap(tris);
    }
    mesh = Mesh{};  // the triangles are the build's own now
}

uint64_t Bvh::digest() const {
    uint64_t h = 1469598103934665603ULL;  // FNV-1a
    auto mix = [&h](const void* p, size_t n) {
        for (size_t i = 0; i < n; ++i) h = (h ^ static_cast<const unsigned char*>(p)[i]) * 1099511628211ULL;
    };
    static_assert(sizeof(BvhNode) == 32, "no padding in a node");  // (and every node is zeroed when made)
    mix(nodes.data(), nodes.size() * sizeof(BvhNode));
    for (const Prim& p : prims) {
        mix(&p.kind, sizeof p.kind);
        mix(&p.index, sizeof p.index);
        mix(&p.shape, sizeof p.shape);
    }
    return h;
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
