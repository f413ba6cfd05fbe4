// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// A ray's interval inside an axis-aligned box, written once for clip_ray_to_box (field.cpp: every
// field's clip_ray and the octree walk's start) and the GPU backend's pixel kernel.
#include "host_device.hpp"

namespace d2vr::detail {

/// Narrows [t0, t1] to the crossings ta, tb in either order, with std::max / std::min's semantics
/// (a NaN crossing leaves the bound).
D2VR_HD inline void narrow(double ta, double tb, double& t0, double& t1) {
    if (ta > tb) {
        const double s = ta;
        ta = tb;
        tb = s;
    }
    t0 = t0 < ta ? ta : t0;
    t1 = tb < t1 ? tb : t1;
}

/// Narrows [t0, t1] to where o + t d lies in [lo, hi] (slabs per axis; a ray parallel to an axis
/// misses unless inside its slab); false where the interval ends up empty.
D2VR_HD inline bool clip_to_box(const double* lo, const double* hi, const double* o, const double* d, double& t0,
                                double& t1) {
    for (int a = 0; a < 3; ++a) {
        if (d[a] == 0.0) {
            if (o[a] < lo[a] || o[a] > hi[a]) return false;
            continue;
        }
        const double inv = 1.0 / d[a];
        narrow((lo[a] - o[a]) * inv, (hi[a] - o[a]) * inv, t0, t1);
    }
    return t0 <= t1;
}

}  // namespace d2vr::detail
