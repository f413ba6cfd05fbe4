// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// Helpers shared by the stability tests and the property sweep: a cube phantom (flat faces, edges
// and corners, exact chord-length line integrals).
#include <d2vr/field.hpp>
#include <d2vr/phantom.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <string>

namespace d2vr_stability_test {

/// A cube of density rho and half side a about the origin, turned by phi about z.
class CubePhantom final : public d2vr::AnalyticField {
public:
    CubePhantom(double a, double phi, double rho) : m_a(a), m_c(std::cos(phi)), m_s(std::sin(phi)), m_rho(rho) {}
    double value_at(const std::array<double, 3>& p) const override {
        const auto q = to_local(p);
        return std::abs(q[0]) <= m_a && std::abs(q[1]) <= m_a && std::abs(q[2]) <= m_a ? m_rho : 0.0;
    }
    std::array<double, 3> gradient_at(const std::array<double, 3>&) const override { return {0, 0, 0}; }
    double line_integral(const std::array<double, 3>& o, const std::array<double, 3>& d) const override {
        const double len = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
        const std::array<double, 3> u{d[0] / len, d[1] / len, d[2] / len};
        const std::array<double, 3> ld{m_c * u[0] + m_s * u[1], -m_s * u[0] + m_c * u[1], u[2]};
        double t0 = -1e300, t1 = 1e300;
        const d2vr::Aabb cube{{-m_a, -m_a, -m_a}, {m_a, m_a, m_a}};
        if (!d2vr::clip_ray_to_box(cube, to_local(o), ld, t0, t1)) return 0.0;
        return m_rho * std::max(0.0, t1 - t0);
    }
    bool exact_line_integrals() const override { return true; }
    d2vr::Aabb bounds() const override { return d2vr::Aabb{{-1, -1, -1}, {1, 1, 1}}; }
    std::string name() const override { return "cube"; }

private:
    std::array<double, 3> to_local(const std::array<double, 3>& p) const {
        return {m_c * p[0] + m_s * p[1], -m_s * p[0] + m_c * p[1], p[2]};
    }
    double m_a, m_c, m_s, m_rho;
};

}  // namespace d2vr_stability_test
