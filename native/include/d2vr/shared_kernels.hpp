// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// shaders/d2vr_kernels.glsl compiled as C++: the cubic interpolation weights and the transfer-
// function table indexing that the GLSL preview compiles too, inside d2vr::detail::glslf with the
// one GLSL type they use (vec4 over float) defined. Included by interpolation.hpp and
// transfer_function.hpp; shaders/ is an include directory of d2vr_core.

namespace d2vr::detail::glslf {

/// GLSL's vec4 over float, with the two operators d2vr_kernels.glsl uses.
struct vec4 {
    float x, y, z, w;
};
constexpr vec4 operator*(float s, const vec4& a) { return {s * a.x, s * a.y, s * a.z, s * a.w}; }
constexpr vec4 operator/(const vec4& a, float s) { return {a.x / s, a.y / s, a.z / s, a.w / s}; }

#define D2VR_FLOAT float
#define D2VR_FN inline
#include <d2vr_kernels.glsl>
#undef D2VR_FN
#undef D2VR_FLOAT

}  // namespace d2vr::detail::glslf
