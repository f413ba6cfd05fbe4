// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// A camera's ray through an image position, written once for Camera::ray_at (camera.cpp, the CPU
// renderer's rays) and the GPU backend's pixel kernel (device_kernels.hpp): the camera flattened
// into plain numbers (CameraFrame), then camera.cpp's header comment's view-plane model.
#include "host_device.hpp"

#include <cmath>

namespace d2vr {
struct Camera;
}

namespace d2vr::detail {

/// What a ray needs of a Camera: its location, normalised axes, view plane and clip range.
struct CameraFrame {
    bool perspective = true;
    double loc[3] = {0, 0, 0}, ax[3] = {1, 0, 0}, ay[3] = {0, 1, 0}, az[3] = {0, 0, 1};
    double pixel_size = 1, shift_px_x = 0, shift_px_y = 0, clip_start = 0, clip_end = 1;
    double width = 1, height = 1;  // pixels
};

/// The frame of `camera` (camera.cpp).
CameraFrame camera_frame(const Camera& camera);

/// A ray o + t d, |d| = 1, t in [t_min, t_max].
struct FrameRay {
    double o[3], d[3], t_min, t_max;
};

/// The ray through image position (x_px, y_px) (x right, y down from the top-left corner).
D2VR_HD inline FrameRay camera_ray_at(const CameraFrame& c, double x_px, double y_px) {
    const double X = (x_px - 0.5 * c.width + c.shift_px_x) * c.pixel_size;
    const double Y = ((c.height - y_px) - 0.5 * c.height + c.shift_px_y) * c.pixel_size;
    FrameRay r{};
    if (c.perspective) {
        // Direction (X, Y, -1) in camera space; depth along -Z is 1 per unit of that vector.
        double d[3];
        for (int a = 0; a < 3; ++a) d[a] = c.ax[a] * X + c.ay[a] * Y - c.az[a];
        const double n = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
        for (int a = 0; a < 3; ++a) r.o[a] = c.loc[a], r.d[a] = d[a] * (1.0 / n);
        // depth = t / n  ->  t = depth * n
        r.t_min = c.clip_start * n;
        r.t_max = c.clip_end * n;
    } else {
        for (int a = 0; a < 3; ++a) r.o[a] = c.loc[a] + c.ax[a] * X + c.ay[a] * Y, r.d[a] = c.az[a] * -1.0;
        r.t_min = c.clip_start;
        r.t_max = c.clip_end;
    }
    return r;
}

}  // namespace d2vr::detail
