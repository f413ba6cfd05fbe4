// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// Pre-integration of one ray step through a piecewise-linear transfer-function LUT
// (TransferFunction::segment's model, transfer_function.hpp), written once for the CPU renderer
// and the GPU backend's pixel kernel (device_kernels.hpp).
#include "host_device.hpp"

#include <cstddef>

namespace d2vr {
class TransferFunction;
}

namespace d2vr::detail {

/// What tf_segment (and the GPU kernel's lookup) reads of a TransferFunction: the N x 4 LUT (rgb, sigma), the window's
/// start and index scale in float (as lookup() uses them) and the largest sigma kept.
struct LutView {
    const float* table;
    std::size_t n;
    float vmin, index_scale, max_sigma;
};

/// The view of `tf` (transfer_function.cpp): its table, window start and index scale as lookup()
/// uses them.
LutView lut_view(const TransferFunction& tf);

D2VR_HD inline double seg_max(double a, double b) {
    return a < b ? b : a;
}  // std::max's semantics
D2VR_HD inline double seg_min(double a, double b) {
    return b < a ? b : a;
}  // std::min's semantics

/// The step along which the field runs linearly from `front` to `back`: out[3] = the mean sigma
/// over the values in [front, back], out[0..2] = the sigma-weighted mean colour; `lookup(v, out)`
/// is the point lookup (front == back, and the colour of an invisible step). NaN gives zeros.
template <class Lookup>
D2VR_HD void tf_segment(const LutView& lut, float front, float back, const Lookup& lookup, float* out) {
    if (!(front == front) || !(back == back)) {
        out[0] = out[1] = out[2] = out[3] = 0.0f;
        return;
    }
    // Positions in entry units with lookup()'s float arithmetic (so the entries read are the ones
    // max_sigma() reads for the same values), not yet clamped to the window.
    float sa = (front - lut.vmin) * lut.index_scale, sb = (back - lut.vmin) * lut.index_scale;
    if (sa > sb) {
        const float s = sa;
        sa = sb;
        sb = s;
    }
    if (sa == sb) {  // a point: the plain lookup
        lookup(front, out);
        return;
    }
    // The mean of sigma over [a, b] and of c sigma, integrating each linear piece exactly. Each
    // piece's integral is written as (length) x (mean over the piece), so nothing cancels and a
    // tiny b - a divides out exactly. Infinite field values are taken as far beyond the window.
    const std::size_t n = lut.n;
    const double a = seg_max(double(sa), -1e30), b = seg_min(double(sb), 1e30), last = double(n - 1);
    double is = 0.0, ic[3] = {0.0, 0.0, 0.0};
    auto constant_part = [&](std::size_t k, double len) {  // beyond the window: entry k throughout
        const float* e = lut.table + 4 * k;
        is += double(e[3]) * len;
        for (int c = 0; c < 3; ++c) ic[c] += double(e[c]) * double(e[3]) * len;
    };
    if (a < 0.0) constant_part(0, seg_min(b, 0.0) - a);
    if (b > last) constant_part(n - 1, b - seg_max(a, last));
    const double lo = seg_max(a, 0.0), hi = seg_min(b, last);
    if (hi > lo) {
        std::size_t k = static_cast<std::size_t>(lo);
        if (k > n - 2) k = n - 2;
        for (; double(k) < hi && k + 1 < n; ++k) {
            const double f0 = seg_max(lo, double(k)) - double(k), f1 = seg_min(hi, double(k + 1)) - double(k);
            const double len = f1 - f0;
            if (!(len > 0.0)) continue;
            const float* e0 = lut.table + 4 * k;
            const float* e1 = e0 + 4;
            const double s0 = e0[3], ds = double(e1[3]) - s0;
            const double m1 = 0.5 * (f0 + f1), m2 = (f0 * f0 + f0 * f1 + f1 * f1) / 3.0;  // means of f, f^2
            is += len * (s0 + ds * m1);
            for (int c = 0; c < 3; ++c) {
                const double c0 = e0[c], dc = double(e1[c]) - c0;
                ic[c] += len * (c0 * s0 + (c0 * ds + dc * s0) * m1 + dc * ds * m2);
            }
        }
    }
    const double width = b - a;
    out[3] = float(seg_min(is / width, double(lut.max_sigma)));
    if (is > 0.0) {
        for (int c = 0; c < 3; ++c) out[c] = float(ic[c] / is);
    } else {  // invisible: the colour does not matter; the lookup's keeps it bounded
        float mid[4];
        lookup(0.5f * front + 0.5f * back, mid);
        for (int c = 0; c < 3; ++c) out[c] = mid[c];
    }
}

}  // namespace d2vr::detail
