// SPDX-License-Identifier: GPL-3.0-or-later
#include <d2vr/error.hpp>
#include <d2vr/metrics.hpp>

#include <algorithm>
#include <cmath>
#include <random>

namespace d2vr {

std::vector<float> random_points(const SampleRegion& region, std::size_t n, std::uint64_t seed) {
    if (region.shape == SampleRegion::Shape::box) {
        for (int a = 0; a < 3; ++a)
            if (!std::isfinite(region.box.lo[a]) || !std::isfinite(region.box.hi[a]) || region.box.lo[a] > region.box.hi[a])
                throw_error<InvalidArgument>("random_points: box axis ", a, " is [", region.box.lo[a], ", ",
                                             region.box.hi[a], "]; expected finite lo <= hi (mm)");
    } else if (!(region.radius_mm >= 0) || !std::isfinite(region.radius_mm) || !std::isfinite(region.z_lo_mm) ||
               !std::isfinite(region.z_hi_mm) || region.z_lo_mm > region.z_hi_mm) {
        throw_error<InvalidArgument>("random_points: cylinder radius_mm ", region.radius_mm, ", z [", region.z_lo_mm,
                                     ", ", region.z_hi_mm, "]; expected a finite radius >= 0 and finite z_lo <= z_hi");
    }
    std::mt19937_64 rng(seed);
    std::uniform_real_distribution<double> unit(0.0, 1.0);
    std::vector<float> p(3 * n);
    for (std::size_t k = 0; k < n; ++k) {
        double x, y, z;
        if (region.shape == SampleRegion::Shape::box) {
            x = region.box.lo[0] + unit(rng) * (region.box.hi[0] - region.box.lo[0]);
            y = region.box.lo[1] + unit(rng) * (region.box.hi[1] - region.box.lo[1]);
            z = region.box.lo[2] + unit(rng) * (region.box.hi[2] - region.box.lo[2]);
        } else {
            // Uniform in the disc: r = R sqrt(u) (area element r dr).
            const double r = region.radius_mm * std::sqrt(unit(rng));
            const double phi = 2.0 * 3.14159265358979323846 * unit(rng);
            x = r * std::cos(phi);
            y = r * std::sin(phi);
            z = region.z_lo_mm + unit(rng) * (region.z_hi_mm - region.z_lo_mm);
        }
        p[3 * k] = static_cast<float>(x);
        p[3 * k + 1] = static_cast<float>(y);
        p[3 * k + 2] = static_cast<float>(z);
    }
    return p;
}

ErrorStats field_error(const Field& field, const AnalyticField& reference, const std::vector<float>& points,
                       bool with_gradients, double grad_floor) {
    if (points.size() % 3 != 0)
        throw_error<ShapeError>("field_error: points has ", points.size(), " floats; expected a multiple of 3 (xyz)");
    const std::size_t n = points.size() / 3;
    std::vector<float> f(n);
    field.values(points.data(), n, f.data());
    ErrorStats s;
    double sum2 = 0.0;
    for (std::size_t k = 0; k < n; ++k) {
        const double ref = reference.value_at({points[3 * k], points[3 * k + 1], points[3 * k + 2]});
        if (!std::isfinite(f[k])) {
            ++s.skipped;
            continue;
        }
        const double e = f[k] - ref;
        sum2 += e * e;
        s.max_abs = std::max(s.max_abs, std::abs(e));
        ++s.count;
    }
    s.rms = s.count ? std::sqrt(sum2 / static_cast<double>(s.count)) : 0.0;
    if (with_gradients) {
        std::vector<float> g(3 * n);
        field.gradients(points.data(), n, g.data());
        std::vector<double> angles;
        angles.reserve(n);
        for (std::size_t k = 0; k < n; ++k) {
            const auto r = reference.gradient_at({points[3 * k], points[3 * k + 1], points[3 * k + 2]});
            const double rn = std::sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]);
            const double gn = std::sqrt(double(g[3 * k]) * g[3 * k] + double(g[3 * k + 1]) * g[3 * k + 1] +
                                        double(g[3 * k + 2]) * g[3 * k + 2]);
            if (!(rn > grad_floor) || !(gn > 0.0) || !std::isfinite(gn)) continue;
            const double c = (r[0] * g[3 * k] + r[1] * g[3 * k + 1] + r[2] * g[3 * k + 2]) / (rn * gn);
            angles.push_back(std::acos(std::clamp(c, -1.0, 1.0)) * 180.0 / 3.14159265358979323846);
        }
        if (!angles.empty()) {
            double sum = 0.0;
            for (double a : angles) sum += a;
            s.grad_mean_deg = sum / static_cast<double>(angles.size());
            const std::size_t i95 = std::min(angles.size() - 1, static_cast<std::size_t>(0.95 * static_cast<double>(angles.size())));
            std::nth_element(angles.begin(), angles.begin() + static_cast<long>(i95), angles.end());
            s.grad_p95_deg = angles[i95];
        }
    }
    return s;
}

}  // namespace d2vr
