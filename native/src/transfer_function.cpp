// SPDX-License-Identifier: GPL-3.0-or-later
// Transfer function LUT: construction, opacity-unit conversion, the O(1) range maximum of the
// extinction that DVR culling asks for (a sparse table over the LUT entries), and the exact
// segment integrals of pre-integrated DVR.
#include <d2vr/error.hpp>
#include <d2vr/transfer_function.hpp>

#include "tf_segment.hpp"

#include <algorithm>
#include <bit>
#include <cctype>
#include <cmath>

namespace d2vr {

namespace {

void check_window(const char* where, double vmin, double vmax) {
    if (!std::isfinite(vmin) || !std::isfinite(vmax) || !(vmax > vmin))
        throw_error<InvalidArgument>(where, ": value window invalid; expected finite vmin < vmax, got [",
                                     vmin, ", ", vmax, "]");
}

// Converts the A channel to extinction (1/mm), validating each entry.
float to_sigma(const char* where, std::size_t k, float a, OpacityUnit unit, double ds_ref) {
    if (unit == OpacityUnit::extinction) {
        if (!(a >= 0.0f))
            throw_error<InvalidArgument>(where, ": entry ", k, " extinction must be >= 0; got ", a);
        return std::min(a, TransferFunction::kMaxSigma);
    }
    if (!(a >= 0.0f && a <= 1.0f))
        throw_error<InvalidArgument>(where, ": entry ", k, " opacity must be in [0, 1]; got ", a);
    if (a >= 1.0f) return TransferFunction::kMaxSigma;
    const double sigma = -std::log1p(-double(a)) / ds_ref;
    return float(std::min(sigma, double(TransferFunction::kMaxSigma)));
}

}  // namespace

TransferFunction::TransferFunction(double vmin, double vmax, double max_sigma) {
    check_window("TransferFunction", vmin, vmax);
    if (!(max_sigma >= 0))
        throw_error<InvalidArgument>("TransferFunction: max_sigma must be >= 0; got ", max_sigma);
    m_n = 256;
    m_vmin = vmin;
    m_vmax = vmax;
    m_table.resize(4 * m_n);
    for (std::size_t k = 0; k < m_n; ++k) {
        const float r = float(double(k) / double(m_n - 1));
        m_table[4 * k + 0] = m_table[4 * k + 1] = m_table[4 * k + 2] = r;
        m_table[4 * k + 3] = std::min(float(r * max_sigma), kMaxSigma);
    }
    finish();
}

TransferFunction::TransferFunction(std::vector<std::array<float, 4>> lut, double vmin, double vmax,
                                   OpacityUnit unit, double reference_step_mm) {
    const char* where = "TransferFunction";
    check_window(where, vmin, vmax);
    if (lut.size() < 2)
        throw_error<InvalidArgument>(where, ": LUT too short; expected >= 2 entries, got ", lut.size());
    if (unit == OpacityUnit::opacity_per_step && !(reference_step_mm > 0) )
        throw_error<InvalidArgument>(where, ": reference_step_mm must be positive; got ", reference_step_mm);
    m_n = lut.size();
    m_vmin = vmin;
    m_vmax = vmax;
    m_table.resize(4 * m_n);
    for (std::size_t k = 0; k < m_n; ++k) {
        for (int c = 0; c < 3; ++c) {
            if (!std::isfinite(lut[k][c]))
                throw_error<InvalidArgument>(where, ": entry ", k, " colour must be finite; got ", lut[k][c]);
            m_table[4 * k + c] = lut[k][c];
        }
        m_table[4 * k + 3] = to_sigma(where, k, lut[k][3], unit, reference_step_mm);
    }
    finish();
}

TransferFunction TransferFunction::from_points(const std::vector<TransferPoint>& points, std::size_t n,
                                               OpacityUnit unit, double reference_step_mm, double vmin,
                                               double vmax) {
    const char* where = "TransferFunction.from_points";
    if (points.empty())
        throw_error<InvalidArgument>(where, ": points empty; expected >= 1 control point, got 0");
    if (n < 2 || n > (1u << 20))
        throw_error<InvalidArgument>(where, ": n out of range; expected 2..1048576, got ", n);
    for (std::size_t k = 0; k < points.size(); ++k) {
        if (!std::isfinite(points[k].value))
            throw_error<InvalidArgument>(where, ": point ", k, " value must be finite; got ", points[k].value);
        if (k > 0 && !(points[k].value >= points[k - 1].value))
            throw_error<InvalidArgument>(where, ": points must be sorted by value; point ", k, " has ",
                                         points[k].value, " after ", points[k - 1].value);
    }
    if (!(vmin < vmax)) {
        vmin = points.front().value;
        vmax = points.back().value;
        if (!(vmin < vmax)) vmax = vmin + 1.0;
    }
    std::vector<std::array<float, 4>> lut(n);
    for (std::size_t k = 0; k < n; ++k) {
        const double v = vmin + (vmax - vmin) * double(k) / double(n - 1);
        auto it = std::upper_bound(points.begin(), points.end(), v,
                                   [](double x, const TransferPoint& p) { return x < p.value; });
        if (it == points.begin()) { lut[k] = points.front().rgba; continue; }
        if (it == points.end()) { lut[k] = points.back().rgba; continue; }
        const TransferPoint& a = *(it - 1);
        const TransferPoint& b = *it;
        const double f = b.value > a.value ? (v - a.value) / (b.value - a.value) : 1.0;
        for (int c = 0; c < 4; ++c) {
            double ya = a.rgba[c], yb = b.rgba[c];
            if (c == 3 && unit == OpacityUnit::extinction) {  // sigma = inf: kMaxSigma, not inf - inf = NaN
                ya = std::min(ya, double(kMaxSigma));
                yb = std::min(yb, double(kMaxSigma));
            }
            lut[k][c] = float(ya + f * (yb - ya));
        }
    }
    return TransferFunction(std::move(lut), vmin, vmax, unit, reference_step_mm);
}

void TransferFunction::finish() {
    m_vmin_f = float(m_vmin);
    m_inv_width = index_scale(m_n, m_vmin, m_vmax);
    m_last = float(m_n - 1);
    // Sparse tables: m_sparse[l][i] = max (m_sparse_min: min) sigma over entries i .. i + 2^l - 1.
    m_sparse.clear();
    m_sparse_min.clear();
    std::vector<float> level(m_n);
    for (std::size_t k = 0; k < m_n; ++k) level[k] = m_table[4 * k + 3];
    m_sparse.push_back(level);
    m_sparse_min.push_back(level);
    for (std::size_t span = 1; 2 * span <= m_n; span *= 2) {
        const std::vector<float>& prev = m_sparse.back();
        const std::vector<float>& prev_min = m_sparse_min.back();
        std::vector<float> next(m_n - 2 * span + 1), next_min(m_n - 2 * span + 1);
        for (std::size_t i = 0; i < next.size(); ++i) {
            next[i] = std::max(prev[i], prev[i + span]);
            next_min[i] = std::min(prev_min[i], prev_min[i + span]);
        }
        m_sparse.push_back(std::move(next));
        m_sparse_min.push_back(std::move(next_min));
    }
}

float TransferFunction::alpha(float v, float ds_mm) const {
    float e[4];
    lookup(v, e);
    return 1.0f - std::exp(-e[3] * ds_mm);
}

float TransferFunction::min_sigma(float lo, float hi) const {
    if (!(lo <= hi)) return 0.0f;
    // Interpolation between entries stays above their minimum: the entries floor(s(lo)) ..
    // ceil(s(hi)) bound every value in the range from below.
    const std::size_t a = std::min(static_cast<std::size_t>(std::floor(position(lo))), m_n - 1);
    const std::size_t b = std::min(static_cast<std::size_t>(std::ceil(position(hi))), m_n - 1);
    const std::size_t l = std::size_t(std::bit_width(b - a + 1)) - 1;
    const std::vector<float>& t = m_sparse_min[l];
    return std::min(t[a], t[b + 1 - (std::size_t(1) << l)]);
}

float TransferFunction::max_sigma(float lo, float hi) const {
    if (!(lo <= hi)) return 0.0f;  // empty range (or NaN): no value, nothing visible
    // The same float arithmetic as lookup(), which is monotone in v, so every v in [lo, hi] has its
    // position s in [s(lo), s(hi)] and reads entries floor(s), ceil(s) (a + f (b - a) with f = 0 is
    // exactly a, and with f = 1 exactly b when a = 0 or b = 0).
    // Entries with non-zero weight: floor(s) and, when s is not an entry, floor(s) + 1 = ceil(s).
    const std::size_t a = std::min(static_cast<std::size_t>(std::floor(position(lo))), m_n - 1);
    const std::size_t b = std::min(static_cast<std::size_t>(std::ceil(position(hi))), m_n - 1);
    const std::size_t l = std::size_t(std::bit_width(b - a + 1)) - 1;  // 2^l <= length < 2^(l+1)
    const std::vector<float>& t = m_sparse[l];
    return std::max(t[a], t[b + 1 - (std::size_t(1) << l)]);
}

void TransferFunction::segment(float front, float back, float* out) const {
    detail::tf_segment(detail::lut_view(*this), front, back, [this](float v, float* o) { lookup(v, o); }, out);
}

detail::LutView detail::lut_view(const TransferFunction& tf) {
    return {tf.m_table.data(), tf.m_n, tf.m_vmin_f, tf.m_inv_width, TransferFunction::kMaxSigma};
}

}  // namespace d2vr
