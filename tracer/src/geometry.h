// Vectors, rays, intervals and the three primitive intersections. Plain C++, no Python.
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
inline double max_abs(const Vec3& a) { return std::max({std::fabs(a.x), std::fabs(a.y), std::fabs(a.z)}); }
inline Vec3 vmin(const Vec3& a, const Vec3& b) { return {std::min(a.x, b.x), std::min(a.y, b.y), std::min(a.z, b.z)}; }
inline Vec3 vmax(const Vec3& a, const Vec3& b) { return {std::max(a.x, b.x), std::max(a.y, b.y), std::max(a.z, b.z)}; }

// An open interval (lo, hi) of ray parameters: the smallpt/RTOW "interval" instead of tmin/tmax pairs.
struct Interval {
    double lo, hi;
    bool contains(double t) const { return t > lo && t < hi; }
};

struct Ray {
    Vec3 o, d;  // d is unit length
};

// Secondary rays start this far (relative to the hit point's magnitude and distance) off the surface.
// Double precision keeps intersection error near 1e-15 relative, so 1e-11 is a scale-free margin of about
// a thousand; 1e-9 was measured to move 0.5 % of the pixels of a scene placed 1e5 from the origin.
constexpr double kRelativeOffset = 1e-11;
inline double spawn_offset(const Vec3& p, double t) {
    return kRelativeOffset * std::max({max_abs(p), t, 1e-300});
}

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

// Sphere: the discriminant is formed from the ray's closest approach (|f - (f.d)d|^2), which stays
// accurate when the sphere is small and far away; the nearer root comes from the stable quadratic form.
inline bool intersect(const Sphere& s, const Ray& ray, Interval iv, double& t_out) {
    Vec3 f = ray.o - s.c;
    double b = dot(f, ray.d);
    Vec3 perp = f - ray.d * b;
    double disc = s.r * s.r - dot(perp, perp);
    if (disc < 0) return false;
    double c = dot(f, f) - s.r * s.r;
    double sq = std::sqrt(disc);
    double q = b > 0 ? -b - sq : -b + sq;  // -b -/+ sq with matching sign: no cancellation
    double t0 = q != 0 ? c / q : -b, t1 = q;
    if (t0 > t1) std::swap(t0, t1);
    if (iv.contains(t0)) { t_out = t0; return true; }
    if (iv.contains(t1)) { t_out = t1; return true; }
    return false;
}

// Rectangle: the implicit plane dot(n, p - c) = 0, then the extent test; a ray parallel to the plane misses.
inline bool intersect(const Rect& r, const Ray& ray, Interval iv, double& t_out, double& a, double& b) {
    double denom = dot(ray.d, r.n);
    if (std::fabs(denom) < 1e-14) return false;
    double t = dot(r.c - ray.o, r.n) / denom;
    if (!iv.contains(t)) return false;
    Vec3 p = ray.o + ray.d * t - r.c;
    a = dot(p, r.u);
    b = dot(p, r.v);
    if (std::fabs(a) > r.hu || std::fabs(b) > r.hv) return false;
    t_out = t;
    return true;
}

// Triangle: Moller-Trumbore in double. Barycentrics get a tolerance of 1e-12 (far above double rounding,
// far below any visible size) so that a ray through an edge shared by two triangles hits at least one of
// them: no cracks. A zero-area triangle has det == 0 and is never hit.
constexpr double kBarycentricSlack = 1e-12;
inline bool intersect(const Triangle& tri, const Ray& ray, Interval iv, double& t_out) {
    Vec3 pv = cross(ray.d, tri.e2);
    double det = dot(tri.e1, pv);
    if (det == 0 || !std::isfinite(det)) return false;
    double inv = 1.0 / det;
    Vec3 tv = ray.o - tri.v0;
    double u = dot(tv, pv) * inv;
    if (u < -kBarycentricSlack || u > 1 + kBarycentricSlack) return false;
    Vec3 qv = cross(tv, tri.e1);
    double v = dot(ray.d, qv) * inv;
    if (v < -kBarycentricSlack || u + v > 1 + kBarycentricSlack) return false;
    double t = dot(tri.e2, qv) * inv;
    if (!iv.contains(t)) return false;
    t_out = t;
    return true;
}

}  // namespace wt
