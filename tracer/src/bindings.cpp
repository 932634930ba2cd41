// The only file that sees Python: converts numpy arrays (already validated by tracer/flatten.py) into
// SceneData, and releases the GIL while the core renders.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/optional.h>
#include <nanobind/stl/string.h>

#include <chrono>
#include <stdexcept>
#include <string>

#include "scene.h"
#include "simd.h"

namespace nb = nanobind;
using namespace nb::literals;

namespace {

template <typename T, size_t C>
using In2 = nb::ndarray<const T, nb::shape<-1, C>, nb::c_contig, nb::device::cpu>;
using InI = nb::ndarray<const int32_t, nb::shape<-1>, nb::c_contig, nb::device::cpu>;
using OutRgb = nb::ndarray<float, nb::shape<-1, -1, 3>, nb::c_contig, nb::device::cpu>;
using OutF = nb::ndarray<float, nb::shape<-1, -1>, nb::c_contig, nb::device::cpu>;
using OutI = nb::ndarray<int32_t, nb::shape<-1, -1>, nb::c_contig, nb::device::cpu>;
using OutPts = nb::ndarray<double, nb::shape<-1, -1, -1, 2>, nb::c_contig, nb::device::cpu>;
using OutComp = nb::ndarray<float, nb::shape<3, -1, -1, 3>, nb::c_contig, nb::device::cpu>;

wt::Vec3 v3(const double* p) { return {p[0], p[1], p[2]}; }

void require(bool ok, const char* what) {
    if (!ok) throw std::invalid_argument(what);
}

struct CoreScene {
    wt::SceneData data;
    double build_seconds = 0;

    CoreScene(In2<double, 14> camera, In2<double, 10> materials, In2<double, 7> lights,
              In2<double, 4> spheres, InI sphere_shape, In2<double, 14> rects, InI rect_shape,
              In2<double, 3> vertices, In2<int32_t, 3> faces, InI tri_shape, InI shape_material, int width,
              int height, int build_threads) {
        require(build_threads >= 0 && build_threads <= 1024, "build_threads must be 0 to 1024");
        require(camera.shape(0) == 1, "camera must have one row");
        require(width > 0 && height > 0, "resolution must be positive");
        require(sphere_shape.shape(0) == spheres.shape(0) && rect_shape.shape(0) == rects.shape(0) &&
                    tri_shape.shape(0) == faces.shape(0), "shape id arrays must match primitives");
        const double* c = camera.data();
        data.camera = wt::Camera{v3(c), v3(c + 3), v3(c + 6), v3(c + 9), c[12], c[13], width, height};
        for (size_t i = 0; i < materials.shape(0); ++i) {
            const double* m = materials.data() + 10 * i;
            int kind = static_cast<int>(m[0]);
            require(kind >= 0 && kind <= 3, "unknown material kind");
            data.materials.push_back(
                wt::Material{static_cast<wt::MatKind>(kind), v3(m + 1), v3(m + 4), m[7], m[8], m[9]});
        }
        for (size_t i = 0; i < lights.shape(0); ++i) {
            const double* l = lights.data() + 7 * i;
            data.lights.push_back(wt::Light{l[0] != 0, v3(l + 1), v3(l + 4)});
        }
        const size_t n_shapes = shape_material.shape(0);
        for (size_t i = 0; i < n_shapes; ++i) {
            require(shape_material.data()[i] >= 0 &&
                        static_cast<size_t>(shape_material.data()[i]) < data.materials.size(),
                    "shape material out of range");
            data.shape_material.push_back(shape_material.data()[i]);
        }
        auto shape_of = [&](const InI& ids, size_t i) {
            int32_t s = ids.data()[i];
            require(s >= 0 && static_cast<size_t>(s) < n_shapes, "primitive shape id out of range");
            return static_cast<uint32_t>(s);
        };
        wt::Bvh& bvh = data.bvh;
        const size_t n_prims = spheres.shape(0) + rects.shape(0) + faces.shape(0);
        bvh.prims.reserve(n_prims);
        bvh.spheres.reserve(spheres.shape(0));
        bvh.rects.reserve(rects.shape(0));
        for (size_t i = 0; i < spheres.shape(0); ++i) {
            const double* s = spheres.data() + 4 * i;
            bvh.spheres.push_back(wt::Sphere{v3(s), s[3]});
            bvh.prims.push_back({wt::PrimKind::Sphere, static_cast<uint32_t>(i), shape_of(sphere_shape, i)});
        }
        for (size_t i = 0; i < rects.shape(0); ++i) {
            const double* r = rects.data() + 14 * i;
            bvh.rects.push_back(wt::Rect{v3(r), v3(r + 3), v3(r + 6), v3(r + 9), r[12], r[13]});
            bvh.prims.push_back({wt::PrimKind::Rect, static_cast<uint32_t>(i), shape_of(rect_shape, i)});
        }
        // Meshes come indexed (every mesh's vertices, and faces into them), as the scene holds them: the
        // build gathers the triangles from them once, in its leaf order (Bvh::mesh), with no copy of them
        // here or on the Python side.
        const int32_t* fc = faces.data();
        const int64_t n_vertices = static_cast<int64_t>(vertices.shape(0));
        for (size_t i = 0; i < faces.shape(0); ++i) {
            const int32_t* f = fc + 3 * i;
            require(f[0] >= 0 && f[0] < n_vertices && f[1] >= 0 && f[1] < n_vertices && f[2] >= 0 &&
                        f[2] < n_vertices, "face index out of range");
            bvh.prims.push_back({wt::PrimKind::Triangle, static_cast<uint32_t>(i), shape_of(tri_shape, i)});
        }
        bvh.mesh = wt::Bvh::Mesh{vertices.data(), fc, faces.shape(0)};
        nb::gil_scoped_release release;
        auto t0 = std::chrono::steady_clock::now();
        bvh.build(static_cast<unsigned>(build_threads));
        build_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    }

    // Only image is required; an output left None is not asked for, and the core neither sums nor writes it.
    nb::dict render(int max_depth, int spp, bool jittered, In2<double, 3> bg_amb, uint64_t seed, int threads,
                    OutRgb image, std::optional<OutRgb> variance, std::optional<OutI> shape_id,
                    std::optional<OutI> material, std::optional<OutF> reflection, std::optional<OutF> refraction,
                    std::optional<OutF> occluded, std::optional<OutComp> components,
                    std::optional<OutComp> component_variance, wt::Control& control, uint32_t faults,
                    std::optional<OutPts> points, bool frustum_lists) {
        const int w = data.camera.width, h = data.camera.height;
        auto fits = [&](size_t a, size_t b) { return a == static_cast<size_t>(h) && b == static_cast<size_t>(w); };
        auto fits2 = [&](const auto& a) { return !a || fits(a->shape(0), a->shape(1)); };
        auto fits_c = [&](const auto& a) { return !a || fits(a->shape(1), a->shape(2)); };
        require(fits(image.shape(0), image.shape(1)) && fits2(variance) && fits2(shape_id) && fits2(material) &&
                    fits2(reflection) && fits2(refraction) && fits2(occluded) && fits_c(components) &&
                    fits_c(component_variance),
                "output arrays must be height x width");
        const bool aovs = shape_id.has_value();
        require(material.has_value() == aovs && reflection.has_value() == aovs && refraction.has_value() == aovs &&
                    occluded.has_value() == aovs, "the five AOV arrays are given together or not at all");
        require(components || !component_variance, "component_variance needs components");
        settings(max_depth, spp, jittered, bg_amb, seed, threads, faults);
        data.settings.frustum_lists = frustum_lists;
        if (points)
            require(fits(points->shape(0), points->shape(1)) && points->shape(2) == static_cast<size_t>(spp),
                    "points must be height x width x spp x 2");
        auto ptr = [](auto& a) { return a ? a->data() : nullptr; };
        wt::Outputs out{};
        out.w = w; out.h = h;
        out.image = image.data(); out.variance = ptr(variance); out.shape_id = ptr(shape_id);
        out.material = ptr(material); out.reflection = ptr(reflection); out.refraction = ptr(refraction);
        out.occluded = ptr(occluded); out.components = ptr(components);
        out.component_variance = ptr(component_variance); out.points = ptr(points);
        wt::RayCounts counts;
        bool finished;
        double seconds;
        {
            nb::gil_scoped_release release;
            auto t0 = std::chrono::steady_clock::now();
            finished = wt::render(data, out, control, counts);
            seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        }
        nb::dict stats;
        stats["finished"] = finished;
        stats["seconds"] = seconds;
        stats["camera_rays"] = counts.camera;
        stats["shadow_rays"] = counts.shadow;
        stats["reflection_rays"] = counts.reflection;
        stats["refraction_rays"] = counts.refraction;
        stats["nonfinite_samples"] = counts.nonfinite;
        stats["overflowed_pixels"] = counts.overflowed;
        stats["truncated_samples"] = counts.truncated;
        return stats;
    }

    void settings(int max_depth, int spp, bool jittered, const In2<double, 3>& bg_amb, uint64_t seed, int threads,
                  uint32_t faults) {
        require(bg_amb.shape(0) == 2, "bg_amb must be 2 x 3");
        require(spp >= 1 && max_depth >= 0 && threads >= 1, "bad render settings");
        data.settings = wt::Settings{max_depth, spp, jittered, v3(bg_amb.data()), v3(bg_amb.data() + 3), seed,
                                     threads, faults};
    }

    // One camera sample's ray tree, recorded by the render's own code (wt::explain), as plain Python data.
    nb::dict explain(int max_depth, int spp, bool jittered, In2<double, 3> bg_amb, uint64_t seed, uint32_t faults,
                     int x, int y, int sample) {
        settings(max_depth, spp, jittered, bg_amb, seed, 1, faults);
        require(x >= 0 && x < data.camera.width && y >= 0 && y < data.camera.height, "pixel outside the image");
        require(sample >= 0 && sample < spp, "sample index outside 0 .. spp - 1");
        wt::Recording rec{};
        rec.x = x; rec.y = y; rec.sample = sample;
        bool recorded;
        {
            nb::gil_scoped_release release;
            recorded = wt::explain(data, rec);
        }
        if (!recorded) throw std::runtime_error("this core was built without the recorder (TRACER_RECORDER=OFF)");
        auto vec = [](const double* a) { return nb::make_tuple(a[0], a[1], a[2]); };
        nb::list nodes;
        for (const wt::NodeRecord& n : rec.nodes) {
            nb::dict d;
            d["parent"] = n.parent; d["depth"] = n.depth;
            d["kind"] = static_cast<int>(n.kind); d["status"] = static_cast<int>(n.status);
            d["light"] = n.light; d["shape"] = n.shape; d["material"] = n.material; d["entering"] = n.entering != 0;
            d["no_reflect"] = static_cast<int>(n.no_reflect); d["no_refract"] = static_cast<int>(n.no_refract);
            d["origin"] = vec(n.o); d["direction"] = vec(n.d); d["tmax"] = n.tmax;
            d["t"] = n.t; d["point"] = vec(n.p); d["normal"] = vec(n.n); d["cos"] = n.cos;
            d["F"] = n.F; d["eta"] = n.eta; d["weight"] = vec(n.weight); d["factor"] = vec(n.factor);
            d["albedo"] = vec(n.albedo); d["local"] = vec(n.local); d["radiance"] = vec(n.radiance);
            nodes.append(d);
        }
        nb::dict out;
        out["nodes"] = nodes;
        out["point"] = nb::make_tuple(rec.px, rec.py);
        out["value"] = vec(rec.value);
        return out;
    }
};

}  // namespace

NB_MODULE(_core, m) {
    m.doc() = "C++ core of the Whitted tracer. Use tracer.render(); this module takes flat arrays.";
    nb::class_<wt::Control>(m, "Control", "Progress of a render, and a flag that stops it early.")
        .def(nb::init<>())
        .def_prop_ro("pixels_done", [](const wt::Control& c) { return c.pixels_done.load(); })
        .def("cancel", [](wt::Control& c) { c.cancel.store(true); });
    // The vectors the core was compiled for (simd.h), and whether for the building machine's own chip.
    m.attr("SIMD") = WT_AVX512 ? "avx512" : (WT_AVX2 ? "avx2" : "plain arrays");
#ifdef WT_NATIVE
    m.attr("NATIVE") = true;
#else
    m.attr("NATIVE") = false;
#endif
    m.attr("MIN_WEIGHT") = wt::kMinWeight;
    m.attr("MAX_SPECULAR_RAYS") = wt::kMaxSpecularRays;
    m.attr("FAULT_NO_SHADOWS") = static_cast<uint32_t>(wt::kNoShadows);
    m.attr("FAULT_CONSTANT_FRESNEL") = static_cast<uint32_t>(wt::kConstantFresnel);
    m.attr("FAULT_CORRELATED_JITTER") = static_cast<uint32_t>(wt::kCorrelatedJitter);
    m.attr("FAULT_HALF_STRATUM") = static_cast<uint32_t>(wt::kHalfStratum);
    m.attr("FAULT_SHARED_SEQUENCE") = static_cast<uint32_t>(wt::kSharedSequence);
    m.attr("FAULT_SNELL_INVERTED") = static_cast<uint32_t>(wt::kSnellInverted);
    m.attr("FAULT_REFLECTION_TILT") = static_cast<uint32_t>(wt::kReflectionTilt);
    m.attr("FAULT_SHADOW_NO_OFFSET") = static_cast<uint32_t>(wt::kShadowNoOffset);
    m.attr("FAULT_FRUSTUM_DROP_LEAF") = static_cast<uint32_t>(wt::kFrustumDropLeaf);
    m.attr("FAULT_FALLOFF_LINEAR") = static_cast<uint32_t>(wt::kFalloffLinear);
    m.attr("FAULT_MIRROR_SQUARED") = static_cast<uint32_t>(wt::kMirrorSquared);
    m.attr("FAULT_AMBIENT_NO_ALBEDO") = static_cast<uint32_t>(wt::kAmbientNoAlbedo);
    m.attr("FAULT_FRESNEL_COS_I") = static_cast<uint32_t>(wt::kFresnelCosI);
    nb::class_<CoreScene>(m, "Scene", "A flattened scene with its BVH built.")
        .def(nb::init<In2<double, 14>, In2<double, 10>, In2<double, 7>, In2<double, 4>, InI, In2<double, 14>,
                      InI, In2<double, 3>, In2<int32_t, 3>, InI, InI, int, int, int>(),
             "camera"_a, "materials"_a, "lights"_a, "spheres"_a, "sphere_shape"_a, "rects"_a, "rect_shape"_a,
             "vertices"_a, "faces"_a, "tri_shape"_a, "shape_material"_a, "width"_a, "height"_a,
             "build_threads"_a = 0)
        .def_ro("build_seconds", &CoreScene::build_seconds)
        // The bench's intersect-only measure (primary.cpp): {"seconds", "hits"}.
        .def("intersect_primary", [](const CoreScene& s, int threads) {
            if (threads < 1 || threads > 1024) throw std::invalid_argument("threads must be 1 to 1024");
            wt::PrimaryStats r;
            {
                nb::gil_scoped_release release;
                r = wt::intersect_primary(s.data, threads);
            }
            nb::dict d;
            d["seconds"] = r.seconds;
            d["hits"] = r.hits;
            return d;
        }, "threads"_a)
        .def_prop_ro("bvh_nodes", [](const CoreScene& s) { return s.data.bvh.nodes.size(); })
        .def_prop_ro("primitives", [](const CoreScene& s) { return s.data.bvh.prims.size(); })
        .def_prop_ro("sah_cost", [](const CoreScene& s) { return s.data.bvh.sah_cost(); })
        .def_prop_ro("bvh_digest", [](const CoreScene& s) { return s.data.bvh.digest(); })
        .def("render", &CoreScene::render, "max_depth"_a, "spp"_a, "jittered"_a, "bg_amb"_a, "seed"_a,
             "threads"_a, "image"_a, "variance"_a.none(), "shape_id"_a.none(), "material"_a.none(),
             "reflection"_a.none(), "refraction"_a.none(), "occluded"_a.none(), "components"_a.none(),
             "component_variance"_a.none(), "control"_a, "faults"_a = 0,
             "points"_a = nb::none(), "frustum_lists"_a = true)
        .def("explain", &CoreScene::explain, "max_depth"_a, "spp"_a, "jittered"_a, "bg_amb"_a, "seed"_a,
             "faults"_a, "x"_a, "y"_a, "sample"_a);
}
