// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// What the sampler's loops (projection_sampler.hpp, window_lookup.hpp) need of a
// ProjectionField's tables, flattened into plain pointers and sizes (ProjectionField fills it),
// the loops' chunk shape, and the parallel-beam row set-up they share.
#include <d2vr/interpolation.hpp>
#include <d2vr/projection_model.hpp>

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>

namespace d2vr::sampler {

constexpr std::size_t kChunk = 128;
constexpr std::size_t kViewBlock = 32;

struct Geometry1 {  // what the kernel needs of the field, flattened
    const float* q;
    const float* dq;
    const std::uint16_t* qh;  // float16 storage (q, dq null then)
    const std::uint16_t* dqh;
    const float* scale_q;  // per view (float16 storage)
    const float* scale_dq;
    std::size_t pitch, rows_padded, view_stride;
    float apron_u, apron_v;
    float cols, rows;
    int max_base_u, max_base_v;
};


/// Parallel beam: the kernel rows of a point at height z, the same for every view (`a0` is any
/// view's affine rows; v depends on z alone). Writes the T row weights to wv and returns the
/// first row's offset (row index times pitch); `miss` is 1 where v leaves the detector.
template <Interpolation I, int T>
inline int shared_rows_at(const Geometry1& g, const AffineView<float>& a0, float z, float* wv, int& miss) {
    constexpr int first = T == 4 ? -1 : 0;
    const float v = a0.v_z_only(z);
    miss = static_cast<int>(v < 0.0f) | static_cast<int>(v > g.rows);
    float sv = v - 0.5f + g.apron_v;
    if constexpr (I == Interpolation::nearest) sv += 0.5f;
    const float fv0 = std::floor(sv);
    detail::kernel_weights<I>(sv - fv0, wv, nullptr);
    return std::min(std::max(static_cast<int>(fv0) + first, 0), g.max_base_v) * static_cast<int>(g.pitch);
}

}  // namespace d2vr::sampler
