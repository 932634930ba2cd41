// Vectors, rays, boxes and the primitives. Plain C++, no Python.
#pragma once
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>

namespace wt {

struct Vec3 {
    double x, y, z;  // left uninitialised by default: ray queues are resized every batch, and zero-filling
    Vec3() = default;  // them showed up in profiles. Write Vec3{0, 0, 0} where zero is meant.
    constexpr Vec3(double a, double b, double c) : x(a), y(b), z(c) {}
    double operator[](int i) const { return i == 0 ? x : (i == 1 ? y : z); }
    Vec3 operator+(const Vec3& o) const { return {x + o.x, y + o.y, z + o.z}; }
    Vec3 operator-(const Vec3& o) const { return {x - o.x, y - o.y, z - o.z}; }
    Vec3 operator*(const Vec3& o) const { return {x * o.x, y * o.y, z * o.z}; }
    Vec3 operator*(double s) const { return {x * s, y * s, z * s}; }
    Vec3 operator-() const { return {-x, -y, -z}; }
    Vec3& operator+=(const Vec3& o) { x += o.x; y += o.y; z += o.z; return *this; }
};
inline double dot(const Vec3& a, const Vec3& b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
inline Vec3 cross(const Vec3& a, const Vec3& b) {
    return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}
inline double length(const Vec3& a) { return std::sqrt(dot(a, a)); }
inline Vec3 normalize(const Vec3& a) { return a * (1.0 / length(a)); }
inline Vec3 vmin(const Vec3& a, const Vec3& b) { return {std::min(a.x, b.x), std::min(a.y, b.y), std::min(a.z, b.z)}; }
inline Vec3 vmax(const Vec3& a, const Vec3& b) { return {std::max(a.x, b.x), std::max(a.y, b.y), std::max(a.z, b.z)}; }

// Secondary rays start this far (relative to the hit point's magnitude and distance) off the surface:
// kRelativeOffset * max(|p|_inf, t) (render.cpp, on whole packets). Double precision keeps intersection
// error near 1e-15 relative, so 1e-11 is a scale-free margin of about a thousand; 1e-9 was measured to
// move 0.5 % of the pixels of a scene placed 1e5 from the origin.
constexpr double kRelativeOffset = 1e-11;

// The ray tree's bounds (SPEC.md, "The work a scene can ask for"), the same in the reference integrator:
// a reflected or refracted ray whose weight (the product of the specular factors above it, largest
// channel) is below kMinWeight is not traced (Whitted's adaptive tree depth), and no camera sample spawns
// more than kMaxSpecularRays reflected and refracted rays (counted in pre-order, reflection first).
constexpr double kMinWeight = 1e-4;
constexpr int kMaxSpecularRays = 65536;

struct Aabb {
    Vec3 lo{std::numeric_limits<double>::infinity(), std::numeric_limits<double>::infinity(),
            std::numeric_limits<double>::infinity()};
    Vec3 hi{-std::numeric_limits<double>::infinity(), -std::numeric_limits<double>::infinity(),
            -std::numeric_limits<double>::infinity()};
    void grow(const Vec3& p) { lo = vmin(lo, p); hi = vmax(hi, p); }
    void grow(const Aabb& b) { lo = vmin(lo, b.lo); hi = vmax(hi, b.hi); }
    Vec3 centre() const { return (lo + hi) * 0.5; }
    double area() const {
        Vec3 e = hi - lo;
        if (e.x < 0) return 0;
        return 2 * (e.x * e.y + e.y * e.z + e.z * e.x);
    }
};

struct Sphere { Vec3 c; double r; };
struct Rect { Vec3 c, u, v, n; double hu, hv; };
struct Triangle { Vec3 v0, e1, e2; };

// Intersections live in packet.cpp (a packet of rays at a time). Their rules:
// - sphere: the discriminant from the ray's closest approach, |f - (f.d) d|^2, which stays accurate for
//   small, distant spheres; the nearer root from the stable quadratic form; a tangent ray (discriminant
//   exactly 0) hits;
// - rectangle: the implicit plane dot(n, p - c) = 0, then the extent; a ray parallel to it misses;
// - triangle: Moller-Trumbore. Barycentrics get a slack of 1e-12 (far above double rounding, far below
//   any visible size) so that a ray through an edge shared by two triangles hits at least one of them: no
//   cracks. A zero-area triangle has det == 0 and is never hit.
constexpr double kBarycentricSlack = 1e-12;

}  // namespace wt
