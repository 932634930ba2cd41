// The scene as the core sees it: flat, validated on the Python side, no Python types.
#pragma once
#include <atomic>
#include <cstdint>
#include <vector>

#include "bvh.h"

namespace wt {

enum class MatKind : int32_t { Diffuse = 0, Checker = 1, Mirror = 2, Glass = 3 };

struct Material {
    MatKind kind;
    Vec3 albedo0, albedo1;  // diffuse albedo, or the checker's two albedos; mirror reflectance in albedo0
    double square = 1;      // checker square side
    double ior_inside = 1.5, ior_outside = 1.0;
};

struct Light {
    bool directional;
    Vec3 pos_or_dir;  // point: position; directional: unit direction of travel
    Vec3 power;       // point: intensity; directional: irradiance
};

struct Camera {
    Vec3 eye, forward, right, up;  // orthonormal
    double tan_x, tan_y;           // half extents of the image plane at distance 1
    int width, height;
};

// Planted bugs for the gate's own tests (mutation testing): a gate that passes these is broken.
// Planted bugs for the gate's and the sampler's own tests (tracer.FAULTS); never set by a normal render.
enum Fault : uint32_t {
    kNoFault = 0, kNoShadows = 1, kConstantFresnel = 2,
    kCorrelatedJitter = 4,  // v = u: the sample's two axes fully correlated
    kHalfStratum = 8,       // u confined to the first half of its stratum
    kSharedSequence = 16,   // every pixel draws the same sequence
};

struct Settings {
    int max_depth;
    int spp;
    bool jittered;
    Vec3 background, ambient;
    uint64_t seed;
    int threads;
    uint32_t faults = kNoFault;
};

struct SceneData {
    Camera camera;
    Settings settings;
    std::vector<Material> materials;
    std::vector<Light> lights;
    std::vector<int32_t> shape_material;  // shape id -> material index
    Bvh bvh;
};

// Shared between the render threads and the caller: progress, and a flag that stops the render early.
struct Control {
    std::atomic<int64_t> pixels_done{0};
    std::atomic<bool> cancel{false};
};

struct RayCounts {
    uint64_t camera = 0, shadow = 0, reflection = 0, refraction = 0, nonfinite = 0;
    uint64_t overflowed = 0;   // pixels whose mean or variance is beyond float32's range
    uint64_t truncated = 0;    // camera samples whose tree reached kMaxSpecularRays
    void add(const RayCounts& o) {
        camera += o.camera; shadow += o.shadow; reflection += o.reflection; refraction += o.refraction;
        nonfinite += o.nonfinite; overflowed += o.overflowed; truncated += o.truncated;
    }
};

// Output buffers owned by the caller, each width * height (times 3 for colours).
struct Outputs {
    float* image;
    float* variance;       // variance of the pixel mean, per channel
    int32_t* shape_id;     // first hit of the pixel's first sample, -1 for a miss
    int32_t* material;     // its material kind, -1 for a miss
    float* reflection;     // fraction of samples to which a reflected ray contributed
    float* refraction;     // fraction of samples to which a refracted ray contributed
    float* occluded;       // mean number of lights occluded at the first (diffuse) hit
    double* points = nullptr;  // debug (tracer.sample_points): each sample's raster point (x, y), pixel-major
};

// Renders the whole image; returns false when cancelled. Deterministic for any thread count.
bool render(const SceneData& scene, const Outputs& out, Control& control, RayCounts& counts);

}  // namespace wt
