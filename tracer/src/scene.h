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

// Planted bugs for the gate's, the sampler's and explain's own tests (tracer.FAULTS), mutation testing: a
// gate that passes these is broken. Never set by a normal render.
enum Fault : uint32_t {
    kNoFault = 0, kNoShadows = 1, kConstantFresnel = 2,
    kCorrelatedJitter = 4,  // v = u: the sample's two axes fully correlated
    kHalfStratum = 8,       // u confined to the first half of its stratum
    kSharedSequence = 16,   // every pixel draws the same sequence
    kSnellInverted = 32,    // the refracted direction bends with n2 / n1 (Fresnel and weights stay right)
    kReflectionTilt = 64,   // reflected directions tilted by 0.05 towards +y (about 3 degrees)
    kShadowNoOffset = 128,  // shadow rays start on the surface itself (self-shadowing acne)
    kFrustumDropLeaf = 256, // each cell's frustum list loses its last leaf (pixels.h): what its test must see
    kFalloffLinear = 512,   // a point light falls off as 1 / r, not 1 / r^2
    kMirrorSquared = 1024,  // a mirror's reflectance applied twice
    kAmbientNoAlbedo = 2048,  // ambient light added without the surface's albedo
    kFresnelCosI = 4096,    // Fresnel's equations with cos(theta_i) for cos(theta_t)
};

// The three parts of every sample's radiance, split by the first specular event of its path (SPEC.md,
// "Image components"); they add up to the sample.
enum Component : int { kDirect = 0, kViaReflection = 1, kViaRefraction = 2 };
constexpr int kComponents = 3;

struct Settings {
    int max_depth;
    int spp;
    bool jittered;
    Vec3 background, ambient;
    uint64_t seed;
    int threads;
    uint32_t faults = kNoFault;
    bool frustum_lists = true;  // camera packets through their cell's frustum leaves (pixels.h); the same image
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

// Output buffers owned by the caller, each of a window of the image (the whole image for a render, one
// pixel for explain): pixel (x, y) is at (y - y0) * w + (x - x0), times 3 for colours.
// Only image is required. A null buffer is an output not asked for, and nothing is summed or written for
// it: variance; the AOVs (shape_id, material, reflection, refraction and occluded: all five or none);
// components (and component_variance, which may be null alone).
// Every buffer but image, shape_id and material must come zero-filled: zeros are not written to them
// (pixels.h, write_pixel), which saves the memory traffic (and first-touch faults) of planes that stay zero.
struct Outputs {
    int x0 = 0, y0 = 0, w = 0, h = 0;
    float* image;
    float* variance;       // variance of the pixel mean, per channel
    int32_t* shape_id;     // first hit of the pixel's first sample, -1 for a miss
    int32_t* material;     // its material kind, -1 for a miss
    float* reflection;     // fraction of samples to which a reflected ray contributed
    float* refraction;     // fraction of samples to which a refracted ray contributed
    float* occluded;       // mean number of lights occluded at the first (diffuse) hit
    // kComponents x pixels x 3: each component's mean, and the variance of that mean. Both must come
    // zero-filled: a pixel's component that received no light is left as it is (not writing the planes of
    // absent components saves their memory traffic, most of the components' cost in a diffuse scene).
    float* components;
    float* component_variance;
    double* points = nullptr;  // debug (tracer.sample_points): each sample's raster point (x, y), pixel-major
    size_t index(int x, int y) const { return static_cast<size_t>(y - y0) * w + static_cast<size_t>(x - x0); }
};

// One node of a recorded ray tree (explain): a ray, what it hit and what it returned. Pre-order: a node's
// shadow rays, then its reflected subtree, then its refracted one.
enum class NodeKind : int32_t { Camera = 0, Reflected = 1, Refracted = 2, Shadow = 3 };
enum class NodeStatus : int32_t {
    Missed = 0,      // no hit: the background
    Diffuse = 1,     // a diffuse hit: ambient and its shadow rays
    Specular = 2,    // a mirror or glass hit: its reflected and refracted children
    DepthLimit = 3,  // a specular hit at max_depth: black
    Lit = 4,         // a shadow ray that reached its light
    Occluded = 5,    // a shadow ray blocked (by blocker)
    Behind = 6,      // the light is behind this side of the surface: no shadow ray is traced
};
// Why a specular hit has no reflected or refracted child (NodeRecord::no_reflect / no_refract).
enum class Skip : int32_t { None = 0, NotApplicable = 1, TotalInternal = 2, LowWeight = 3, Budget = 4 };

struct NodeRecord {
    int32_t parent, depth;
    NodeKind kind;
    NodeStatus status;
    int32_t light = -1;     // shadow rays: the light
    int32_t shape = -1;     // the hit shape (or the shadow ray's blocker), -1 for none
    int32_t material = -1;  // the hit material's index in the scene
    int32_t entering = 0;   // 1 when the ray meets the side the normal points to
    Skip no_reflect = Skip::None, no_refract = Skip::None;
    double o[3], d[3], tmax;  // the ray (tmax: a shadow ray's extent, else infinite)
    double t = 0, p[3] = {0, 0, 0}, n[3] = {0, 0, 0};  // hit distance, point, geometric normal
    double cos = 0;          // |cos| between the ray and the normal
    double F = 0, eta = 0;   // glass: Fresnel reflectance, n1 / n2
    double weight[3];        // the product of the specular factors from the camera
    double factor[3];        // this ray's own factor from its parent: 1, F, (1 - F) eta^2 or a reflectance
    double albedo[3] = {0, 0, 0};
    double local[3] = {0, 0, 0};     // what the node adds itself: background, albedo x ambient, or the light
    double radiance[3] = {0, 0, 0};  // what it returns: local + the sum of its children's factor x radiance
};

struct Recording {
    int x, y, sample;          // what to record
    double px = 0, py = 0;     // the sample's raster point
    double value[3] = {0, 0, 0};  // the sample's radiance as the render sums it into the pixel
    std::vector<NodeRecord> nodes;
};

// Renders the whole image; returns false when cancelled. Deterministic for any thread count.
bool render(const SceneData& scene, const Outputs& out, Control& control, RayCounts& counts);

// Traces one camera sample of pixel (x, y) with the render's own code, recording its ray tree. False when
// the core was built without the recorder (TRACER_RECORDER=OFF).
bool explain(const SceneData& scene, Recording& rec);

// For the bench (primary.cpp): closest hits of one centred camera ray per pixel, in 4 x 4 packets, and
// nothing else; the seconds it took and the rays that hit.
struct PrimaryStats {
    double seconds;
    int64_t hits;
};
PrimaryStats intersect_primary(const SceneData& scene, int threads);

}  // namespace wt
