// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// What a finished ray writes into its pixel, written once for the CPU renderer (tile_walker.hpp's
// write_value_pixel / write_dvr_pixel, finish_partial) and the GPU backend's pixel kernel.
#include "host_device.hpp"

namespace d2vr::detail {

/// MIP and DRR: the background where the ray missed the domain (`any` false), else grey v mapped
/// through the value window [w0, w1] (if w0 < w1), alpha 1.
D2VR_HD inline void value_pixel(float* px, bool any, double v, const float* background, double w0, double w1) {
    if (!any) {
        for (int c = 0; c < 4; ++c) px[c] = background[c];
        return;
    }
    if (w0 < w1) v = (v - w0) / (w1 - w0);
    px[0] = px[1] = px[2] = float(v);
    px[3] = 1.0f;
}

/// DVR: the premultiplied colour C and transmittance T of the ray over the background.
D2VR_HD inline void dvr_pixel(float* px, const float* C, float T, const float* background) {
    for (int c = 0; c < 3; ++c) px[c] = C[c] + T * background[c];
    px[3] = (1.0f - T) + T * background[3];
}

}  // namespace d2vr::detail
