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
#include <cstdint>
#include <limits>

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

namespace {

// Floats in their order as integers, for bisection over all floats (NaN excluded): the sign-
// magnitude bits with the negative half mirrored. The map is its own inverse.
std::int32_t mirror_negatives(std::int32_t i) { return i >= 0 ? i : std::int32_t(0x80000000u - std::uint32_t(i)); }
std::int32_t float_order(float v) { return mirror_negatives(std::bit_cast<std::int32_t>(v)); }
float order_float(std::int32_t i) { return std::bit_cast<float>(mirror_negatives(i)); }

// The smallest float v in [-inf, +inf] with pred(v), pred being monotone (false, then true) and
// true at +inf.
template <class Pred>
float first_float_where(Pred pred) {
    std::int64_t lo = float_order(-std::numeric_limits<float>::infinity()),
                 hi = float_order(std::numeric_limits<float>::infinity());
    if (pred(order_float(std::int32_t(lo)))) return order_float(std::int32_t(lo));
    while (hi - lo > 1) {  // pred(lo) false, pred(hi) true
        const std::int64_t mid = lo + (hi - lo) / 2;
        (pred(order_float(std::int32_t(mid))) ? hi : lo) = mid;
    }
    return order_float(std::int32_t(hi));
}

}  // namespace

// lookup() of v reads entries k = d2vr_tf_entry(s) and k + 1 at s = position(v) and returns
// a + f (b - a), f = s - k. Over a run of entries k0 .. k1 equal in a channel, every s in [k0, k1]
// gives that channel exactly: either both entries lie in the run (b - a = 0), or k = k1 and f = 0.
// A run needs two entries (k1 = N - 1 alone is read as a + 1 (b - a), not exactly b), except the
// first entry alone: s = 0 reads it with f = 0. position() is monotone in v, so the values with s
// in [k0, k1] are one range of floats, found by bisection; position() clamps, so a run from entry
// 0 (to entry N - 1) reaches -inf (+inf).
void TransferFunction::find_point_classes() {
    struct Run {
        std::size_t k0, k1;
    };
    std::vector<Run> runs;
    auto equal_at = [&](std::size_t a, std::size_t b, bool all) {
        for (int c = all ? 0 : 3; c < 4; ++c)
            if (m_table[4 * a + c] != m_table[4 * b + c]) return false;
        return true;
    };
    for (int pass = 0; pass < 2; ++pass) {  // 0: extinction 0; 1: all channels constant, extinction > 0
        for (std::size_t k0 = 0; k0 < m_n;) {
            const bool start = pass == 0 ? m_table[4 * k0 + 3] == 0.0f : m_table[4 * k0 + 3] > 0.0f;
            std::size_t k1 = k0;
            if (start)
                while (k1 + 1 < m_n && equal_at(k0, k1 + 1, pass == 1)) ++k1;
            if (start && (k1 > k0 || k0 == 0)) runs.push_back({k0, k1});
            k0 = k1 + 1;
        }
    }
    // The widest runs (in entries; those reaching an end count as endless) first.
    auto width = [&](const Run& r) { return r.k0 == 0 || r.k1 + 1 == m_n ? m_n : r.k1 - r.k0; };
    std::stable_sort(runs.begin(), runs.end(), [&](const Run& a, const Run& b) { return width(a) > width(b); });
    if (runs.size() > ValueClasses::kMax) runs.resize(ValueClasses::kMax);
    std::sort(runs.begin(), runs.end(), [](const Run& a, const Run& b) { return a.k0 < b.k0; });
    constexpr float inf = std::numeric_limits<float>::infinity();
    m_point_classes = ValueClasses{};
    if (!std::isfinite(m_inv_width)) return;  // a degenerate window: positions may be NaN
    // lookup(v) equals entry k in channels c0 .. 3.
    auto reads_entry = [&](float v, std::size_t k, int c0) {
        float e[4];
        lookup(v, e);
        for (int c = c0; c < 4; ++c)
            if (e[c] != m_table[4 * k + c]) return false;
        return true;
    };
    for (const Run& r : runs) {
        const float k0 = float(r.k0), k1 = float(r.k1);
        const float lo = r.k0 == 0 ? -inf : first_float_where([&](float v) { return position(v) >= k0; });
        const float hi = r.k1 + 1 == m_n ? inf : std::nextafter(first_float_where([&](float v) { return position(v) > k1; }), -inf);
        const float proxy = std::isfinite(lo) ? lo : std::isfinite(hi) ? hi : 0.0f;
        const int c0 = m_table[4 * r.k0 + 3] == 0.0f ? 3 : 0;
        if (!(lo <= hi) || !reads_entry(lo, r.k0, c0) || !reads_entry(hi, r.k1, c0) || !reads_entry(proxy, r.k0, c0))
            continue;  // (a check of the argument above; never seen to fail)
        const std::size_t c = m_point_classes.n++;
        m_point_classes.lo[c] = lo;
        m_point_classes.hi[c] = hi;
        m_point_classes.proxy[c] = proxy;
    }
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
    find_point_classes();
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
