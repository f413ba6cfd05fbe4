// SPDX-License-Identifier: GPL-3.0-or-later
// Centre of rotation from the mirror match of opposite views (see the header for the algebra).
#include <d2vr/center_of_rotation.hpp>
#include <d2vr/error.hpp>

#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <numeric>

namespace d2vr {

namespace {
constexpr const char* kWhere = "estimate_center_of_rotation";

/// Mean squared difference a[j] - b'[j + s] (b' = b mirrored) over rows and the overlap of
/// columns, for every integer shift s in [-smax, smax]; rows taken with a stride to bound cost.
std::vector<double> mirror_ssd(const float* a, const float* b, std::size_t rows, std::size_t cols, long smax,
                               std::size_t row_stride) {
    const long n = static_cast<long>(cols);
    std::vector<double> ssd(static_cast<std::size_t>(2 * smax + 1));
    tbb::parallel_for(-smax, smax + 1, [&](long s) {
        const long j0 = std::max(0L, -s), j1 = std::min(n, n - s);
        double acc = 0.0;
        std::size_t count = 0;
        for (std::size_t y = 0; y < rows; y += row_stride) {
            const float* ra = a + y * cols;
            const float* rb = b + y * cols;
            for (long j = j0; j < j1; ++j) {
                // b'[j + s] = b[U - 1 - j - s]
                const double d = static_cast<double>(ra[j]) - static_cast<double>(rb[n - 1 - j - s]);
                acc += d * d;
            }
            count += static_cast<std::size_t>(j1 - j0);
        }
        ssd[static_cast<std::size_t>(s + smax)] = count ? acc / static_cast<double>(count) : 0.0;
    });
    return ssd;
}

double median(std::vector<double> v) {
    std::sort(v.begin(), v.end());
    const std::size_t n = v.size();
    return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}
}  // namespace

double center_from_opposite_views(const float* a, const float* b, std::size_t rows, std::size_t cols,
                                  double min_overlap, double* residual) {
    if (rows == 0 || cols < 8)
        throw_error<ShapeError>(kWhere, ": views are ", rows, " x ", cols, "; expected at least 1 row and 8 columns");
    if (!(min_overlap > 0.0 && min_overlap <= 1.0))
        throw_error<InvalidArgument>(kWhere, ": min_overlap is ", min_overlap, "; expected a fraction in (0, 1]");
    const long smax = std::max(1L, static_cast<long>(std::floor((1.0 - min_overlap) * static_cast<double>(cols))));
    // Cost is (2 smax + 1) * rows * cols: keep it near 1e8 by striding rows on large detectors.
    const double cost = static_cast<double>(2 * smax + 1) * static_cast<double>(rows) * static_cast<double>(cols);
    const std::size_t stride = std::max<std::size_t>(1, static_cast<std::size_t>(std::ceil(cost / 1e8)));
    const auto ssd = mirror_ssd(a, b, rows, cols, smax, stride);
    const std::size_t k = static_cast<std::size_t>(std::min_element(ssd.begin(), ssd.end()) - ssd.begin());
    if (k == 0 || k + 1 == ssd.size()) {
        const double c_edge = (static_cast<double>(cols) - 1.0 - (static_cast<double>(k) - static_cast<double>(smax))) / 2.0;
        throw_error<GeometryError>(kWhere, ": the best mirror match lies at the edge of the search (centre ", c_edge,
                                   " of ", cols, " columns, overlap ", min_overlap,
                                   "); expected an axis well inside the detector. Are the views 180 deg apart?");
    }
    // Parabola through the three samples around the minimum: vertex offset in (-0.5, 0.5).
    const double y0 = ssd[k - 1], y1 = ssd[k], y2 = ssd[k + 1];
    const double den = y0 - 2.0 * y1 + y2;
    const double off = den > 0.0 ? 0.5 * (y0 - y2) / den : 0.0;
    const double s = static_cast<double>(k) - static_cast<double>(smax) + off;
    if (residual) {
        double e = 0.0;
        std::size_t n = 0;
        for (std::size_t y = 0; y < rows; y += stride)
            for (std::size_t j = 0; j < cols; ++j) {
                e += static_cast<double>(a[y * cols + j]) * a[y * cols + j];
                ++n;
            }
        const double rms = std::sqrt(e / static_cast<double>(std::max<std::size_t>(n, 1)));
        // The parabola's value at its vertex: the mean squared difference at the sub-pixel shift.
        const double y_min = den > 0.0 ? y1 - (y0 - y2) * (y0 - y2) / (8.0 * den) : y1;
        *residual = rms > 0.0 ? std::sqrt(std::max(0.0, y_min)) / rms : 0.0;
    }
    return (static_cast<double>(cols) - 1.0 - s) / 2.0;
}

CenterEstimate estimate_center_of_rotation(const float* data, std::size_t views, std::size_t rows, std::size_t cols,
                                           const std::vector<double>& angles, const CenterOptions& opt) {
    if (angles.size() != views)
        throw_error<ShapeError>(kWhere, ": angles has ", angles.size(), " entries; expected ", views, " (one per view)");
    if (views < 2) throw_error<GeometryError>(kWhere, ": ", views, " view(s); expected at least 2 (an opposite pair)");
    std::size_t r0 = 0, r1 = rows;
    if (opt.rows) {
        r0 = (*opt.rows)[0];
        r1 = (*opt.rows)[1];
        if (r0 >= r1 || r1 > rows)
            throw_error<InvalidArgument>(kWhere, ": rows [", r0, ", ", r1, ") does not fit ", rows,
                                         " rows; expected a non-empty range inside the detector");
    }
    const std::size_t n = rows * cols;
    // Candidate pairs: for each view, the view whose angle is nearest theta + pi (mod 2 pi).
    struct Pair {
        std::size_t a, b;
        double gap;
    };
    std::vector<Pair> pairs;
    double best_gap = std::numeric_limits<double>::infinity();
    std::size_t best_a = 0, best_b = 0;
    for (std::size_t i = 0; i < views; ++i)
        for (std::size_t j = i + 1; j < views; ++j) {
            double d = std::fmod(std::abs(angles[j] - angles[i]), 2.0 * std::numbers::pi);
            const double gap = std::abs(d - std::numbers::pi);
            if (gap < best_gap) {
                best_gap = gap;
                best_a = i;
                best_b = j;
            }
            if (gap <= opt.tolerance_deg * std::numbers::pi / 180.0) pairs.push_back({i, j, gap});
        }
    if (pairs.empty())
        throw_error<GeometryError>(kWhere, ": no two views are 180 deg apart within ", opt.tolerance_deg,
                                   " deg; expected an opposite pair, got closest views ", best_a, " and ", best_b, " (",
                                   angles[best_a] * 180.0 / std::numbers::pi, " and ",
                                   angles[best_b] * 180.0 / std::numbers::pi,
                                   " deg). Give the centre of rotation instead");
    // Only pairs as good as the best (a pair 1 deg off 180 rotates features by r * 1 deg and biases
    // the match); among those, up to max_pairs spread evenly over the scan, the best one first.
    const double slack = std::max(0.0, opt.pair_slack_deg) * std::numbers::pi / 180.0;
    std::vector<Pair> good;
    for (const Pair& p : pairs)
        if (p.gap <= best_gap + slack) good.push_back(p);
    const std::size_t want = std::max<std::size_t>(1, std::min(opt.max_pairs, good.size()));
    pairs.clear();
    const auto best_it = std::min_element(good.begin(), good.end(), [](const Pair& x, const Pair& y) { return x.gap < y.gap; });
    pairs.push_back(*best_it);
    for (std::size_t q = 0; pairs.size() < want && q < want; ++q) {
        const std::size_t idx = q * good.size() / want;
        if (good[idx].a != best_it->a || good[idx].b != best_it->b) pairs.push_back(good[idx]);
    }

    CenterEstimate est;
    est.view_a = pairs[0].a;
    est.view_b = pairs[0].b;
    est.pair_gap_deg =
        (std::fmod(std::abs(angles[pairs[0].b] - angles[pairs[0].a]), 2.0 * std::numbers::pi) - std::numbers::pi) *
        180.0 / std::numbers::pi;
    const std::size_t nr = r1 - r0;
    for (const Pair& p : pairs) {
        double res = 0.0;
        const double c = center_from_opposite_views(data + p.a * n + r0 * cols, data + p.b * n + r0 * cols, nr, cols,
                                                    opt.min_overlap, &res);
        est.per_pair_px.push_back(c);
        if (&p == &pairs.front()) est.residual = res;
    }
    est.pairs_used = pairs.size();
    est.center_px = median(est.per_pair_px);
    // Row blocks of the first pair: how steady the estimate is along the axis.
    const std::size_t blocks = std::max<std::size_t>(1, std::min(opt.row_blocks, nr));
    if (blocks > 1) {
        for (std::size_t bk = 0; bk < blocks; ++bk) {
            const std::size_t b0 = r0 + bk * nr / blocks, b1 = r0 + (bk + 1) * nr / blocks;
            try {
                est.per_block_px.push_back(center_from_opposite_views(data + pairs[0].a * n + b0 * cols,
                                                                      data + pairs[0].b * n + b0 * cols, b1 - b0, cols,
                                                                      opt.min_overlap));
            } catch (const GeometryError&) {
                est.per_block_px.push_back(std::numeric_limits<double>::quiet_NaN());  // a featureless block
            }
            const double d = std::abs(est.per_block_px.back() - est.center_px);
            est.spread_px = std::isfinite(d) ? std::max(est.spread_px, d) : est.spread_px;
        }
    }
    est.cor_offset_px = cor_offset_from_center(est.center_px, cols);
    return est;
}

CenterEstimate estimate_center_of_rotation(const ProjectionSet& set, const CenterOptions& options) {
    CenterEstimate e = estimate_center_of_rotation(set.data().data(), set.views(), set.rows(), set.cols(),
                                                   set.geometry().angles_rad, options);
    e.cor_offset_px = e.center_px + 0.5 - set.geometry().center_u_px;
    return e;
}

}  // namespace d2vr
