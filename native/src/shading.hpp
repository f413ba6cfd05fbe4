// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// The renderer's shading, compiled from the same source as the GLSL preview's:
// shaders/d2vr_shading.glsl, included here inside d2vr::detail::glsl with the few GLSL types and
// built-ins it uses (vec3, vec4, dot, length, max, pow, isinf) defined over double. C++ callers use
// the wrappers below, which take the renderer's std::array vectors.
#include <algorithm>
#include <array>
#include <cmath>

namespace d2vr::detail {

namespace glsl {

struct vec3 {
    double x = 0, y = 0, z = 0;
    constexpr vec3() = default;
    constexpr vec3(double a, double b, double c) : x(a), y(b), z(c) {}
    constexpr explicit vec3(double s) : x(s), y(s), z(s) {}
};
struct vec4 {
    double x = 0, y = 0, z = 0, w = 0;
};
constexpr vec3 operator-(const vec3& a) { return {-a.x, -a.y, -a.z}; }
constexpr vec3 operator+(const vec3& a, const vec3& b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
constexpr vec3 operator-(const vec3& a, const vec3& b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
constexpr vec3 operator*(const vec3& a, double s) { return {a.x * s, a.y * s, a.z * s}; }
constexpr vec3 operator/(const vec3& a, double s) { return {a.x / s, a.y / s, a.z / s}; }
constexpr double dot(const vec3& a, const vec3& b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
inline double length(const vec3& a) { return std::sqrt(dot(a, a)); }
inline double max(double a, double b) { return std::max(a, b); }
inline double pow(double a, double b) { return std::pow(a, b); }
inline bool isinf(double a) { return std::isinf(a); }

#define D2VR_REAL double
#define D2VR_FN inline
#include <d2vr_shading.glsl>
#undef D2VR_FN
#undef D2VR_REAL

}  // namespace glsl

inline glsl::vec3 to_glsl(const std::array<double, 3>& v) { return {v[0], v[1], v[2]}; }

/// Shading constants of a render: Shading as a GLSL vec4 (ambient, diffuse, specular, shininess).
inline glsl::vec4 shading_coefficients(float ambient, float diffuse, float specular, float shininess) {
    return {double(ambient), double(diffuse), double(specular), double(shininess)};
}

}  // namespace d2vr::detail
