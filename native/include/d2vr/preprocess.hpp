// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// Pre-processing a CT user expects, one view (rows x cols floats, [row][col]) at a time:
//  - flat/dark correction and -log:  p = -log((I - dark) / (flat - dark));
//  - ratios <= 0 (I at or below dark: a noisy or saturated-dark pixel) are replaced by the
//    smallest positive ratio of the same view ("at least as dark as the darkest measured pixel"),
//    and counted; ratios above 1 (I > flat, noise) are kept (p < 0) and counted;
//  - dead detector pixels (flat <= dark) have no valid ratio in any view: they are filled along
//    their row by linear interpolation between the nearest live pixels, and counted;
//  - crop ([first, end) rows and columns) and bin (mean of n_r x n_c blocks; a remainder that
//    does not fill a block is dropped).
#include <array>
#include <cstddef>
#include <cstdint>
#include <vector>

#include <d2vr/manifest.hpp>

namespace d2vr {

/// What flat/dark correction did. Summed over views by `merge`.
struct CorrectionCounts {
    std::size_t values = 0;            ///< pixel values corrected (views x rows x cols)
    std::size_t clamped_ratios = 0;    ///< ratio <= 0 replaced by the view's smallest positive ratio
    std::size_t ratios_above_one = 0;  ///< I > flat (kept, p < 0)
    std::size_t dead_pixels = 0;       ///< detector pixels with flat <= dark (per detector, not per view)
    std::size_t filled_values = 0;     ///< values filled from row neighbours (dead pixels x views)
    double min_ratio = 0.0;            ///< smallest positive ratio seen (the clamp floor used)
    double max_ratio = 0.0;            ///< largest ratio seen
    /// Adds another view's counts (dead_pixels is a detector property: kept, not summed).
    void merge(const CorrectionCounts& other);
};

/// Detector pixels where flat <= dark (1 = dead). Throws InvalidArgument if flat or dark is not
/// finite (naming the pixel) or if more than max_fraction of the pixels are dead.
std::vector<std::uint8_t> dead_pixel_mask(const float* flat, const float* dark, std::size_t rows,
                                          std::size_t cols, double max_fraction = 0.01,
                                          const char* where = "flat_dark_correct");

/// One view of intensities -> line integrals, in place. flat/dark: rows x cols (dark may be
/// null: zero). dead: from dead_pixel_mask (may be null: computed). Throws InvalidArgument if no
/// pixel of the view has a positive ratio (the view is entirely at or below dark).
void flat_dark_correct(float* view, const float* flat, const float* dark, const std::uint8_t* dead,
                       std::size_t rows, std::size_t cols, CorrectionCounts& counts,
                       const char* where = "flat_dark_correct");

/// Whole stack (views x rows x cols) in place, TBB over views. Returns the summed counts.
CorrectionCounts flat_dark_correct_stack(std::vector<float>& stack, std::size_t views, std::size_t rows,
                                         std::size_t cols, const std::vector<float>& flat,
                                         const std::vector<float>& dark, double max_dead_fraction = 0.01);

/// Combines n frames of `pixels` floats each ([frame][pixel]) into one by mean or median.
std::vector<float> combine_frames(const std::vector<float>& frames, std::size_t n, std::size_t pixels,
                                  FrameCombine how);

/// Copies rows [r0, r1) x cols [c0, c1) of a rows x cols view into out ((r1-r0) x (c1-c0)).
void crop_view(const float* in, std::size_t rows, std::size_t cols, std::array<std::size_t, 2> crop_rows,
               std::array<std::size_t, 2> crop_cols, float* out);

/// Mean of br x bc blocks: out is (rows / br) x (cols / bc); remainders are dropped.
void bin_view(const float* in, std::size_t rows, std::size_t cols, std::size_t br, std::size_t bc, float* out);

/// Where a raw column index (pixel centres at integers) lands after cropping from c0 and binning
/// by b: (c - c0 + 0.5) / b - 0.5. Same rule for rows.
double column_after_crop_bin(double raw_index, std::size_t first, std::size_t bin);
/// Inverse of column_after_crop_bin.
double column_before_crop_bin(double index, std::size_t first, std::size_t bin);

}  // namespace d2vr
