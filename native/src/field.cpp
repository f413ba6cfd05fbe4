// SPDX-License-Identifier: GPL-3.0-or-later
#include <d2vr/field.hpp>

#include <algorithm>
#include <cmath>
#include <vector>

namespace d2vr {

void Field::values_along_ray(const std::array<float, 3>& o, const std::array<float, 3>& d, float t0, float dt,
                             std::size_t n, float* out) const {
    std::vector<float> p(3 * n);
    for (std::size_t k = 0; k < n; ++k) {
        const float t = t0 + static_cast<float>(k) * dt;
        for (int a = 0; a < 3; ++a) p[3 * k + a] = o[a] + t * d[a];
    }
    values(p.data(), n, out);
}

bool clip_ray_to_box(const Aabb& box, const std::array<double, 3>& o, const std::array<double, 3>& d, double& t0,
                     double& t1) {
    for (int a = 0; a < 3; ++a) {
        if (d[a] == 0.0) {
            if (o[a] < box.lo[a] || o[a] > box.hi[a]) return false;
            continue;
        }
        const double inv = 1.0 / d[a];
        double ta = (box.lo[a] - o[a]) * inv, tb = (box.hi[a] - o[a]) * inv;
        if (ta > tb) std::swap(ta, tb);
        t0 = std::max(t0, ta);
        t1 = std::min(t1, tb);
    }
    return t0 <= t1;
}

bool Field::clip_ray(const std::array<double, 3>& o, const std::array<double, 3>& d, double& t0, double& t1) const {
    return clip_ray_to_box(bounds(), o, d, t0, t1);
}

}  // namespace d2vr
