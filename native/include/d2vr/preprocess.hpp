// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// Pre-processing a CT user expects, one view (rows x cols floats, [row][col]) at a time, as
// separate steps the loader runs in order as stages (docs/preprocessing.md):
//  - flat/dark ratio  r = (I - dark) / (flat - dark), with flat and dark interpolated per view
//    between frames taken before and after the scan (interpolate_frame);
//  - -log: p = -log(r). Ratios <= 0 (I at or below dark) have no line integral: by default they
//    are marked bad and filled like dead pixels (NonPositiveRatios::fill); `clamp` replaces them
//    by the view's smallest positive ratio instead. Ratios above 1 (I > flat, noise) are kept
//    (p < 0). Everything is counted;
//  - dead detector pixels (flat <= dark) have no valid ratio in any view: marked bad (NaN) by the
//    ratio step and, with the bad ratios, filled along their row by linear interpolation between
//    the nearest live pixels (fill_bad_values), and counted;
//  - zingers (remove_zingers) and stripes / rings (remove_stripes_sorting), optional;
//  - crop ([first, end) rows and columns) and bin (mean of n_r x n_c blocks; a remainder that
//    does not fill a block is dropped).
#include <array>
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include <d2vr/manifest.hpp>
#include <d2vr/preprocess_options.hpp>

namespace d2vr {

/// What flat/dark correction did. Summed over views by `merge`.
struct CorrectionCounts {
    std::size_t values = 0;            ///< pixel values corrected (views x rows x cols)
    std::size_t nonpositive_ratios = 0;  ///< ratio <= 0 (filled, or clamped with NonPositiveRatios::clamp)
    std::size_t clamped_ratios = 0;    ///< ratio <= 0 replaced by the view's smallest positive ratio (clamp)
    std::size_t ratios_above_one = 0;  ///< I > flat (kept, p < 0)
    std::size_t dead_pixels = 0;       ///< detector pixels with flat <= dark (per detector, not per view)
    std::size_t filled_values = 0;     ///< values filled from row neighbours (dead x views + ratios <= 0)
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

/// Step 1 of the correction: intensities -> ratios (I - dark) / (flat - dark), in place; dead
/// pixels become NaN (the mark fill_bad_values fills). Adds values, dead_pixels, min_ratio (the
/// smallest positive ratio) and max_ratio to `counts`. Throws InvalidArgument if a live value is
/// not finite (naming row and column) or if no live pixel has a positive ratio.
void flat_dark_ratio(float* view, const float* flat, const float* dark, const std::uint8_t* dead, std::size_t rows,
                     std::size_t cols, CorrectionCounts& counts, const char* where = "flat_dark_correct");

/// Step 2: ratios -> line integrals p = -log(r), in place; NaN (dead) stays NaN. Ratios <= 0:
/// NaN with `fill` (to be filled), the view's smallest positive ratio with `clamp`. Adds
/// nonpositive_ratios, clamped_ratios and ratios_above_one to `counts`.
void minus_log(float* view, std::size_t n, NonPositiveRatios policy, CorrectionCounts& counts);

/// Step 3: fills every NaN value along its row by linear interpolation between the nearest
/// non-NaN neighbours (the nearest one at a row's end; 0 for a row without any). Returns how
/// many were filled.
std::size_t fill_bad_values(float* view, std::size_t rows, std::size_t cols);

/// One view of intensities -> line integrals, in place: the three steps above. flat/dark: rows x
/// cols (dark may be null: zero). dead: from dead_pixel_mask (may be null: computed). Throws
/// InvalidArgument if no pixel of the view has a positive ratio (entirely at or below dark).
void flat_dark_correct(float* view, const float* flat, const float* dark, const std::uint8_t* dead,
                       std::size_t rows, std::size_t cols, CorrectionCounts& counts,
                       const char* where = "flat_dark_correct",
                       NonPositiveRatios policy = StageOptions{}.nonpositive);

/// Whole stack (views x rows x cols) in place, TBB over views. Returns the summed counts.
CorrectionCounts flat_dark_correct_stack(std::vector<float>& stack, std::size_t views, std::size_t rows,
                                         std::size_t cols, const std::vector<float>& flat,
                                         const std::vector<float>& dark, double max_dead_fraction = 0.01,
                                         NonPositiveRatios policy = StageOptions{}.nonpositive);

/// Weight of the "after" frames for view `view` of `views` when flats/darks were taken before
/// and after the scan: t = view / (views - 1) (0 for a single view), the position of the view in
/// acquisition order, so a detector that drifts linearly with time is corrected exactly.
double after_weight(std::size_t view, std::size_t views);
/// out = (1 - t) before + t after, n values (t in [0, 1]).
void interpolate_frame(const float* before, const float* after, std::size_t n, double t, float* out);

/// What remove_zingers did to one view.
struct ZingerCounts {
    std::size_t replaced = 0;  ///< values replaced by their neighbourhood median
    double sigma = 0.0;        ///< robust sigma of the view's median differences
    double threshold = 0.0;    ///< the difference above which a value was replaced
};

/// Replaces outliers of one view in place (ZingerOptions says how); returns what it did.
ZingerCounts remove_zingers(float* view, std::size_t rows, std::size_t cols, const ZingerOptions& options);

/// Sorting-based stripe removal (RingOptions) of a stack (views x rows x cols) in place, one
/// sinogram (detector row) at a time, TBB over rows. Returns how many values changed.
/// Throws InvalidArgument if the window is even, < 3 or wider than the detector.
std::size_t remove_stripes_sorting(std::vector<float>& stack, std::size_t views, std::size_t rows, std::size_t cols,
                                   const RingOptions& options);

/// Checks the stage parameters (threshold > 0, min_difference >= 0, ring size odd in 3..cols)
/// for a detector of `cols` columns; `where` prefixes the message.
void validate_stage_options(const StageOptions& options, std::size_t cols, const std::string& where);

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
