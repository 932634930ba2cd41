// The core's one way of spreading work over threads: the render's tiles (render.cpp), the bench's
// traversal-alone measure (primary.cpp) and the BVH build's passes (bvh.cpp) all run through it.
#pragma once
#include <thread>
#include <vector>

namespace wt {

// Runs work(t) for t = 0 .. n - 1, each on a thread of its own, t = 0 on the calling one; returns when
// all are done. (Threads are started per call: a render or a build runs for milliseconds at least.)
template <class F>
void on_threads(int n, const F& work) {
    std::vector<std::thread> pool;
    for (int t = 1; t < n; ++t) pool.emplace_back([&work, t] { work(t); });
    work(0);
    for (auto& th : pool) th.join();
}

}  // namespace wt
