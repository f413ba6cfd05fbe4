// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// What every field's range bounds share (projection_field_bounds.cpp, grid_field_bounds.cpp):
// outward rounding to float, the negative-lobe widening of a kernel, and the rounding margins.
// Rounding: the cells arrive widened (CellLattice), detector footprints are widened by
// kPixelWiden pixel, and sums by a relative kSumMargin of sum_i w_i max|Q| (the sampler's float
// interpolation and 32-view float blocks err by < ~2e-6 of that, see projection_field.cpp).
#include <d2vr/interpolation.hpp>

#include <cmath>
#include <limits>

namespace d2vr::detail {

constexpr float kInf = std::numeric_limits<float>::infinity();
constexpr double kPixelWiden = 1e-3;  // detector pixels
constexpr double kSumMargin = 1e-5;   // of sum_i w_i max|Q_i| (or of max|f| for one grid)

/// Rounds a double bound outwards to float.
inline float round_down(double x) {
    float f = float(x);
    if (double(f) > x) f = std::nextafter(f, -kInf);
    return f;
}
inline float round_up(double x) {
    float f = float(x);
    if (double(f) < x) f = std::nextafter(f, kInf);
    return f;
}

/// Negative-lobe widening factor |N| of a kernel in `dims` dimensions: Catmull-Rom has per axis
/// sum_j |a_j| = 1 + f(1-f) <= 5/4, so S = (5/4)^dims and |N| = (S - 1) / 2 (9/32 in 2-D,
/// 61/128 in 3-D); the kernels with non-negative weights have 0.
inline double lobe_factor(Interpolation interp, int dims) {
    if (interp != Interpolation::catmull_rom) return 0.0;
    const double s = std::pow(1.25, dims);
    return 0.5 * (s - 1.0);
}

}  // namespace d2vr::detail
