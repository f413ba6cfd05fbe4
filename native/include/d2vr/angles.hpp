// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// Checks and selections on the view angles of a scan, shared by the manifest parser and the
// loader: a bound on declared counts, the plausibility of the stated unit (degrees labelled
// "rad" and radians labelled "deg" are refused with what was probably meant), the view
// selection of a manifest's "views" block, and a 360-degree scan's repeated end view.
// Angles are radians; view indices are 0-based indices of the stored views.
#include <array>
#include <cstddef>
#include <numbers>
#include <optional>
#include <string>
#include <vector>

namespace d2vr {

/// Most views a scan may declare (angles.count, an angle file, a raw shape). No scanner records
/// more; a larger number is a typo (or hostile input) and is refused before anything is allocated.
inline constexpr std::size_t kMaxViews = 1000000;

/// A span stated as radians may exceed a full turn by this much (10 degrees: an overshoot of a few
/// views); beyond it the numbers are taken to be degrees.
inline constexpr double kUnitCheckTurnMarginRad = 10.0 * std::numbers::pi / 180.0;
/// Degrees whose numbers span at most a full turn's radians (2 pi) with more than this many views
/// are taken to be radians (a real scan of 51+ views over < 6.3 degrees does not exist).
inline constexpr std::size_t kUnitCheckMinViews = 50;
/// The last view repeats the first when their angles agree modulo 360 degrees within this (0.01 deg).
inline constexpr double kRepeatedEndViewToleranceRad = 0.01 * std::numbers::pi / 180.0;

/// Refuses angles whose span does not fit the unit they were stated in ("deg" or "rad"), with
/// what was probably meant: a span over 2 pi + 10 deg stated as rad ("looks like degrees"), or a
/// span of at most 2 pi in degree numbers over more than 50 views stated as deg ("looks like
/// radians"). `where` and `field` name them; `override_hint` says how to switch the check off.
/// Throws GeometryError.
void check_angle_unit(const std::vector<double>& angles_rad, const std::string& unit, const std::string& where,
                      const std::string& field, const std::string& override_hint);

/// Whether the last angle repeats the first modulo a full turn (a 360-degree scan that ends where
/// it began), within kRepeatedEndViewToleranceRad. Needs at least 3 views.
bool last_view_repeats_first(const std::vector<double>& angles_rad);

/// Which of the stored views a set keeps (the manifest's "views" block). Applied to the images and
/// the angles alike: first the range, then every step-th view of it, then the skip list.
struct ViewSelection {
    std::optional<std::array<std::size_t, 2>> range;  ///< [first, end) of the stored views (half-open)
    std::size_t step = 1;                             ///< every step-th view, counted from range's first
    std::vector<std::size_t> skip;                    ///< stored view indices left out
    /// Whether it keeps every view (nothing given).
    bool keeps_all() const { return !range && step == 1 && skip.empty(); }
};

/// The stored view indices a selection keeps out of `views`, in order. Throws InvalidArgument,
/// naming `where` and the views.* field, for a range or skip index outside [0, views), or when
/// nothing is left.
std::vector<std::size_t> select_views(const ViewSelection& selection, std::size_t views, const std::string& where);

}  // namespace d2vr
