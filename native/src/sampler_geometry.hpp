// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// What the sampler's loops (projection_sampler.hpp, window_lookup.hpp) need of a
// ProjectionField's tables, flattened into plain pointers and sizes (ProjectionField fills it).
#include <cstddef>
#include <cstdint>

namespace d2vr::sampler {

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

}  // namespace d2vr::sampler
