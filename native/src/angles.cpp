// SPDX-License-Identifier: GPL-3.0-or-later
// Angle plausibility, view selection and the repeated end view (see angles.hpp).
#include <d2vr/angles.hpp>
#include <d2vr/error.hpp>

#include <algorithm>
#include <cmath>
#include <numbers>

namespace d2vr {

namespace {
constexpr double kTurn = 2.0 * std::numbers::pi;
}  // namespace

void check_angle_unit(const std::vector<double>& a, const std::string& unit, const std::string& where,
                      const std::string& field, const std::string& override_hint) {
    if (a.size() < 2) return;
    const auto [lo, hi] = std::minmax_element(a.begin(), a.end());
    const double span_rad = *hi - *lo;
    if (!std::isfinite(span_rad)) return;  // validate_angles names the bad value
    if (unit == "rad" && span_rad > kTurn + kUnitCheckTurnMarginRad)
        throw_error<GeometryError>(where, ": ", field, " spans ", span_rad, " rad (",
                                   span_rad * 180.0 / std::numbers::pi,
                                   " deg) stated as rad; expected at most 2 pi + 10 deg (one turn). This looks like "
                                   "degrees: state the unit as deg (the numbers span ", span_rad,
                                   " degrees), or ", override_hint);
    const double span_numbers = span_rad * 180.0 / std::numbers::pi;  // the numbers as written, in degrees
    if (unit == "deg" && a.size() > kUnitCheckMinViews && span_numbers <= kTurn * (1.0 + 1e-9))
        throw_error<GeometryError>(where, ": ", field, " spans ", span_numbers, " deg over ", a.size(),
                                   " views stated as deg; expected more than 2 pi (6.283) degrees for a scan of more than ",
                                   kUnitCheckMinViews, " views. This looks like radians (", span_numbers,
                                   " rad = ", span_numbers * 180.0 / std::numbers::pi,
                                   " deg): state the unit as rad, or ", override_hint);
}

bool last_view_repeats_first(const std::vector<double>& a) {
    if (a.size() < 3) return false;
    const double d = std::remainder(a.back() - a.front(), kTurn);  // in [-pi, pi]
    // A genuine full turn moved at least most of the way round: 0 deg then 0.001 deg is not a repeat.
    return std::abs(d) <= kRepeatedEndViewToleranceRad && std::abs(a.back() - a.front()) > std::numbers::pi;
}

std::vector<std::size_t> select_views(const ViewSelection& s, std::size_t views, const std::string& where) {
    std::size_t first = 0, end = views;
    if (s.range) {
        first = (*s.range)[0];
        end = (*s.range)[1];
        if (first >= end || end > views)
            throw_error<InvalidArgument>(where, ": views.range is [", first, ", ", end, "); expected a non-empty "
                                         "half-open range within the ", views, " stored views [0, ", views, "), got end ",
                                         end);
    }
    if (s.step < 1) throw_error<InvalidArgument>(where, ": views.step is 0; expected an integer >= 1");
    for (std::size_t k = 0; k < s.skip.size(); ++k)
        if (s.skip[k] >= views)
            throw_error<InvalidArgument>(where, ": views.skip[", k, "] is ", s.skip[k], "; expected a stored view index "
                                         "in [0, ", views - 1, "] (", views, " views), got ", s.skip[k]);
    std::vector<std::size_t> skip(s.skip);
    std::sort(skip.begin(), skip.end());
    std::vector<std::size_t> kept;
    for (std::size_t i = first; i < end; i += s.step) {
        if (!std::binary_search(skip.begin(), skip.end(), i)) kept.push_back(i);
        if (end - i <= s.step) break;  // (i + step would pass end; also keeps i + step from wrapping)
    }
    if (kept.empty())
        throw_error<InvalidArgument>(where, ": views keeps no view of the ", views, " stored (range [", first, ", ", end,
                                     "), step ", s.step, ", ", s.skip.size(), " skipped); expected at least one");
    return kept;
}

}  // namespace d2vr
