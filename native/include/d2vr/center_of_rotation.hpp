// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// Centre of rotation from opposite views. In parallel beam the view at theta + pi is the mirror
// image of the view at theta about the axis: p(theta + pi, u) = p(theta, 2 u_axis - u). With column
// index c at u = c + 0.5, mirroring view b (b'[k] = b[U - 1 - k]) gives a[j] = b'[j + s] with
// s = U - 1 - 2 c_axis. The shift s is found by minimising the mean squared difference over the
// overlap of all chosen rows (integer search, then a parabola through the three best: sub-pixel),
// and c_axis = (U - 1 - s) / 2 is the axis as a 0-based column index (pixel centres at integers).
// The geometry's offset follows: cor_offset_px = c_axis + 0.5 - U / 2.
#include <d2vr/projection_set.hpp>

#include <array>
#include <cstddef>
#include <optional>
#include <vector>

namespace d2vr {

/// How the estimate is made.
struct CenterOptions {
    std::optional<std::array<std::size_t, 2>> rows;  ///< [first, end) rows used; default all
    double tolerance_deg = 1.0;   ///< a pair may be 180 deg apart within this (else GeometryError)
    double pair_slack_deg = 0.05; ///< pairs used: gap within this of the best pair's gap
    std::size_t max_pairs = 8;    ///< at most this many of them, spread evenly over the scan
    double min_overlap = 0.5;     ///< shifts keep at least this fraction of the columns overlapping
    std::size_t row_blocks = 8;   ///< per-block estimates for the spread (robustness report)
};

/// The estimate and how much to trust it.
struct CenterEstimate {
    double center_px = 0.0;       ///< 0-based column index of the axis (pixel centres at integers)
    double cor_offset_px = 0.0;   ///< center_px + 0.5 - U / 2 (ParallelGeometry::cor_offset_px)
    std::size_t view_a = 0, view_b = 0;  ///< the pair closest to 180 deg apart
    double pair_gap_deg = 0.0;    ///< |theta_b - theta_a| - 180 for that pair
    std::size_t pairs_used = 0;
    std::vector<double> per_pair_px;   ///< estimate of each pair
    std::vector<double> per_block_px;  ///< estimate of each row block (first pair)
    double spread_px = 0.0;       ///< max |per_block - center| (0 if a single block)
    double residual = 0.0;        ///< RMS difference at the optimum (parabola vertex) / RMS of the view (0 = perfect mirror)
};

/// Estimates the axis of a stack data[view][row][col] with angles (rad) from opposite views.
/// The result is the median over pairs. Throws GeometryError if no pair is 180 deg apart
/// within tolerance (naming the closest), ShapeError on bad sizes.
CenterEstimate estimate_center_of_rotation(const float* data, std::size_t views, std::size_t rows,
                                           std::size_t cols, const std::vector<double>& angles_rad,
                                           const CenterOptions& options = {});

/// Same, for a ProjectionSet (its geometry's angles).
CenterEstimate estimate_center_of_rotation(const ProjectionSet& set, const CenterOptions& options = {});

/// The axis from one pair: a and b are rows x cols views 180 deg apart. Column index, as above.
/// residual (if not null) gets the normalised RMS difference at the optimum.
double center_from_opposite_views(const float* a, const float* b, std::size_t rows, std::size_t cols,
                                  double min_overlap = 0.5, double* residual = nullptr);

/// Converts a column index (pixel centres at integers) to the geometry's offset, and back.
inline double cor_offset_from_center(double center_px, std::size_t cols) {
    return center_px + 0.5 - 0.5 * static_cast<double>(cols);
}
inline double center_from_cor_offset(double cor_offset_px, std::size_t cols) {
    return cor_offset_px - 0.5 + 0.5 * static_cast<double>(cols);
}
/// The axis of a set's geometry as a column index: center_u_px + cor_offset_px - 0.5.
inline double center_of_rotation_px(const ProjectionSet& set) {
    return set.geometry().center_u_px + set.geometry().cor_offset_px - 0.5;
}

}  // namespace d2vr
