// SPDX-License-Identifier: GPL-3.0-or-later
// Flat/dark correction, -log, dead-pixel filling, crop and bin of projection views.
#include <d2vr/error.hpp>
#include <d2vr/preprocess.hpp>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>
#include <mutex>

namespace d2vr {

namespace {
/// The mark of a value without a line integral (a dead pixel, a ratio <= 0): filled later.
constexpr float kBad = std::numeric_limits<float>::quiet_NaN();
}  // namespace

void CorrectionCounts::merge(const CorrectionCounts& o) {
    const bool first = values == 0;
    values += o.values;
    nonpositive_ratios += o.nonpositive_ratios;
    clamped_ratios += o.clamped_ratios;
    ratios_above_one += o.ratios_above_one;
    filled_values += o.filled_values;
    dead_pixels = std::max(dead_pixels, o.dead_pixels);
    if (o.values > 0) {
        min_ratio = first ? o.min_ratio : std::min(min_ratio, o.min_ratio);
        max_ratio = first ? o.max_ratio : std::max(max_ratio, o.max_ratio);
    }
}

std::vector<std::uint8_t> dead_pixel_mask(const float* flat, const float* dark, std::size_t rows, std::size_t cols,
                                          double max_fraction, const char* where) {
    const std::size_t n = rows * cols;
    std::vector<std::uint8_t> dead(n, 0);
    std::size_t count = 0, first = n;
    for (std::size_t k = 0; k < n; ++k) {
        const float f = flat[k], d = dark ? dark[k] : 0.0f;
        if (!std::isfinite(f))
            throw_error<InvalidArgument>(where, ": flat[", k / cols, "][", k % cols, "] (row, column) is ", f,
                                         "; expected a finite flat field");
        if (!std::isfinite(d))
            throw_error<InvalidArgument>(where, ": dark[", k / cols, "][", k % cols, "] (row, column) is ", d,
                                         "; expected a finite dark field");
        if (!(f > d)) {
            dead[k] = 1;
            if (count++ == 0) first = k;
        }
    }
    if (count > 0 && static_cast<double>(count) > max_fraction * static_cast<double>(n))
        throw_error<InvalidArgument>(where, ": flat <= dark at ", count, " of ", n, " pixels (",
                                     100.0 * static_cast<double>(count) / static_cast<double>(n),
                                     "%, first at row ", first / cols, ", column ", first % cols, ": flat ", flat[first],
                                     ", dark ", dark ? dark[first] : 0.0f, "); expected flat > dark at all but ",
                                     100.0 * max_fraction, "% (dead pixels). Are flat and dark swapped?");
    return dead;
}

namespace {
/// Fills dead pixels of one row by linear interpolation between the nearest live neighbours
/// (or copies the nearest live one at the row's ends). Returns how many were filled.
std::size_t fill_row(float* row, const std::uint8_t* dead, std::size_t cols) {
    std::size_t filled = 0;
    std::size_t c = 0;
    while (c < cols) {
        if (!dead[c]) {
            ++c;
            continue;
        }
        std::size_t e = c;
        while (e < cols && dead[e]) ++e;  // dead run [c, e)
        const bool has_left = c > 0, has_right = e < cols;
        for (std::size_t k = c; k < e; ++k) {
            if (has_left && has_right) {
                const float t = static_cast<float>(k - c + 1) / static_cast<float>(e - c + 1);
                row[k] = (1.0f - t) * row[c - 1] + t * row[e];
            } else if (has_left) {
                row[k] = row[c - 1];
            } else if (has_right) {
                row[k] = row[e];
            } else {
                row[k] = 0.0f;  // the whole row is dead: no information
            }
        }
        filled += e - c;
        c = e;
    }
    return filled;
}
}  // namespace

void flat_dark_ratio(float* view, const float* flat, const float* dark, const std::uint8_t* dead, std::size_t rows,
                     std::size_t cols, CorrectionCounts& counts, const char* where) {
    const std::size_t n = rows * cols;
    double min_pos = std::numeric_limits<double>::infinity(), max_r = -std::numeric_limits<double>::infinity();
    std::size_t dead_count = 0;
    for (std::size_t k = 0; k < n; ++k) {
        if (dead[k]) {
            view[k] = kBad;
            ++dead_count;
            continue;
        }
        if (!std::isfinite(view[k]))
            throw_error<InvalidArgument>(where, ": view[", k / cols, "][", k % cols, "] (row, column) is ", view[k],
                                         "; expected finite intensities");
        const float d = dark ? dark[k] : 0.0f;
        const float r = (view[k] - d) / (flat[k] - d);
        view[k] = r;
        if (r > 0.0f) min_pos = std::min(min_pos, static_cast<double>(r));
        max_r = std::max(max_r, static_cast<double>(r));
    }
    if (dead_count < n && !std::isfinite(min_pos))
        throw_error<InvalidArgument>(where, ": every pixel of the view is at or below dark (largest ratio ", max_r,
                                     "); expected some (I - dark) / (flat - dark) > 0. Wrong dark or flat file?");
    CorrectionCounts c;
    c.values = n;
    c.dead_pixels = dead_count;
    c.min_ratio = dead_count < n ? min_pos : 0.0;
    c.max_ratio = dead_count < n ? max_r : 0.0;
    counts.merge(c);
}

void minus_log(float* view, std::size_t n, NonPositiveRatios policy, CorrectionCounts& counts) {
    // The clamp floor: the smallest positive ratio of this view ("at least as dark as the darkest
    // measured pixel"). NaN (dead) compares false everywhere and stays NaN.
    float floor_r = std::numeric_limits<float>::infinity();
    for (std::size_t k = 0; k < n; ++k)
        if (view[k] > 0.0f) floor_r = std::min(floor_r, view[k]);
    std::size_t nonpositive = 0, clamped = 0, above = 0;
    for (std::size_t k = 0; k < n; ++k) {
        float r = view[k];
        if (std::isnan(r)) continue;
        if (!(r > 0.0f)) {
            ++nonpositive;
            if (policy == NonPositiveRatios::fill || !std::isfinite(floor_r)) {
                view[k] = kBad;
                continue;
            }
            r = floor_r;
            ++clamped;
        } else if (r > 1.0f) {
            ++above;
        }
        view[k] = -std::log(r);
    }
    CorrectionCounts c;
    c.nonpositive_ratios = nonpositive;
    c.clamped_ratios = clamped;
    c.ratios_above_one = above;
    counts.merge(c);
}

std::size_t fill_bad_values(float* view, std::size_t rows, std::size_t cols) {
    std::vector<std::uint8_t> bad(cols);
    std::size_t filled = 0;
    for (std::size_t y = 0; y < rows; ++y) {
        float* row = view + y * cols;
        bool any = false;
        for (std::size_t x = 0; x < cols; ++x) any |= (bad[x] = std::isnan(row[x]) ? 1 : 0) != 0;
        if (any) filled += fill_row(row, bad.data(), cols);
    }
    return filled;
}

void flat_dark_correct(float* view, const float* flat, const float* dark, const std::uint8_t* dead_in,
                       std::size_t rows, std::size_t cols, CorrectionCounts& counts, const char* where,
                       NonPositiveRatios policy) {
    const std::size_t n = rows * cols;
    std::vector<std::uint8_t> own;
    const std::uint8_t* dead = dead_in;
    if (!dead) {
        own = dead_pixel_mask(flat, dark, rows, cols, 1.0, where);
        dead = own.data();
    }
    CorrectionCounts c;
    flat_dark_ratio(view, flat, dark, dead, rows, cols, c, where);
    minus_log(view, n, policy, c);
    c.filled_values = fill_bad_values(view, rows, cols);
    counts.merge(c);
}

CorrectionCounts flat_dark_correct_stack(std::vector<float>& stack, std::size_t views, std::size_t rows,
                                         std::size_t cols, const std::vector<float>& flat,
                                         const std::vector<float>& dark, double max_dead_fraction,
                                         NonPositiveRatios policy) {
    constexpr const char* where = "flat_dark_correct";
    const std::size_t n = rows * cols;
    if (stack.size() != views * n)
        throw_error<ShapeError>(where, ": stack has ", stack.size(), " values; expected views*rows*cols = ", views * n);
    if (flat.size() != n)
        throw_error<ShapeError>(where, ": flat has ", flat.size(), " values; expected rows*cols = ", n);
    if (!dark.empty() && dark.size() != n)
        throw_error<ShapeError>(where, ": dark has ", dark.size(), " values; expected rows*cols = ", n, " (or empty)");
    const float* dk = dark.empty() ? nullptr : dark.data();
    const auto dead = dead_pixel_mask(flat.data(), dk, rows, cols, max_dead_fraction, where);
    for (std::size_t k = 0; k < stack.size(); ++k)
        if (!std::isfinite(stack[k]))
            throw_error<InvalidArgument>(where, ": stack[", k / n, "][", (k % n) / cols, "][", k % cols,
                                         "] (view, row, column) is ", stack[k], "; expected finite intensities");
    CorrectionCounts total;
    std::mutex mu;
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, views), [&](const tbb::blocked_range<std::size_t>& r) {
        CorrectionCounts local;
        for (std::size_t i = r.begin(); i != r.end(); ++i)
            flat_dark_correct(stack.data() + i * n, flat.data(), dk, dead.data(), rows, cols, local, where, policy);
        std::lock_guard<std::mutex> lock(mu);
        total.merge(local);
    });
    return total;
}

std::vector<float> combine_frames(const std::vector<float>& frames, std::size_t n, std::size_t pixels, FrameCombine how) {
    if (n == 0 || frames.size() != n * pixels)
        throw_error<ShapeError>("combine_frames: frames has ", frames.size(), " values; expected n*pixels = ", n, "*",
                                pixels, " with n >= 1");
    std::vector<float> out(pixels);
    if (how == FrameCombine::mean || n <= 2) {
        for (std::size_t p = 0; p < pixels; ++p) {
            double s = 0.0;
            for (std::size_t f = 0; f < n; ++f) s += frames[f * pixels + p];
            out[p] = static_cast<float>(s / static_cast<double>(n));
        }
        return out;
    }
    std::vector<float> tmp(n);
    for (std::size_t p = 0; p < pixels; ++p) {
        for (std::size_t f = 0; f < n; ++f) tmp[f] = frames[f * pixels + p];
        const std::size_t mid = n / 2;
        std::nth_element(tmp.begin(), tmp.begin() + static_cast<std::ptrdiff_t>(mid), tmp.end());
        float m = tmp[mid];
        if (n % 2 == 0) m = 0.5f * (m + *std::max_element(tmp.begin(), tmp.begin() + static_cast<std::ptrdiff_t>(mid)));
        out[p] = m;
    }
    return out;
}

void crop_view(const float* in, std::size_t rows, std::size_t cols, std::array<std::size_t, 2> cr,
               std::array<std::size_t, 2> cc, float* out) {
    if (cr[1] > rows || cc[1] > cols || cr[0] >= cr[1] || cc[0] >= cc[1])
        throw_error<ShapeError>("crop_view: crop rows [", cr[0], ", ", cr[1], ") x cols [", cc[0], ", ", cc[1],
                                ") does not fit a ", rows, " x ", cols, " view; expected non-empty ranges inside it");
    const std::size_t w = cc[1] - cc[0];
    for (std::size_t y = cr[0]; y < cr[1]; ++y) std::copy_n(in + y * cols + cc[0], w, out + (y - cr[0]) * w);
}

void bin_view(const float* in, std::size_t rows, std::size_t cols, std::size_t br, std::size_t bc, float* out) {
    if (br == 0 || bc == 0 || br > rows || bc > cols)
        throw_error<ShapeError>("bin_view: bin ", br, " x ", bc, " does not fit a ", rows, " x ", cols,
                                " view; expected 1 <= bin <= size");
    const std::size_t orow = rows / br, ocol = cols / bc;
    const double inv = 1.0 / static_cast<double>(br * bc);
    for (std::size_t y = 0; y < orow; ++y)
        for (std::size_t x = 0; x < ocol; ++x) {
            double s = 0.0;
            for (std::size_t a = 0; a < br; ++a)
                for (std::size_t b = 0; b < bc; ++b) s += in[(y * br + a) * cols + x * bc + b];
            out[y * ocol + x] = static_cast<float>(s * inv);
        }
}

double column_after_crop_bin(double raw_index, std::size_t first, std::size_t bin) {
    // Index c sits at u = c + 0.5 (edges at integers); cropping shifts u by `first`, binning
    // divides it by `bin`; back to an index: -0.5.
    return (raw_index - static_cast<double>(first) + 0.5) / static_cast<double>(bin) - 0.5;
}

double column_before_crop_bin(double index, std::size_t first, std::size_t bin) {
    return (index + 0.5) * static_cast<double>(bin) - 0.5 + static_cast<double>(first);
}

double after_weight(std::size_t view, std::size_t views) {
    return views > 1 ? static_cast<double>(view) / static_cast<double>(views - 1) : 0.0;
}

void interpolate_frame(const float* before, const float* after, std::size_t n, double t, float* out) {
    const double s = 1.0 - t;
    for (std::size_t k = 0; k < n; ++k) out[k] = static_cast<float>(s * before[k] + t * after[k]);
}

namespace {
/// Median of v[0, n) (n >= 1; reorders v): the middle value, or the mean of the two middle ones.
float median_of(float* v, std::size_t n) {
    const std::size_t mid = n / 2;
    std::nth_element(v, v + mid, v + n);
    const float m = v[mid];
    if (n % 2) return m;
    return 0.5f * (m + *std::max_element(v, v + mid));
}
}  // namespace

ZingerCounts remove_zingers(float* view, std::size_t rows, std::size_t cols, const ZingerOptions& o) {
    const std::size_t n = rows * cols;
    ZingerCounts out;
    if (n == 0) return out;
    // Median of each value's 3 x 3 neighbourhood (the centre included; only neighbours inside the
    // view, so a one-row view is filtered along its row and nothing is replicated), from the
    // original values: a replacement never feeds the next one's median.
    std::vector<float> med(n), diff(n), win(9);
    for (std::size_t y = 0; y < rows; ++y)
        for (std::size_t x = 0; x < cols; ++x) {
            std::size_t m = 0;
            for (std::size_t yy = y > 0 ? y - 1 : 0; yy <= std::min(rows - 1, y + 1); ++yy)
                for (std::size_t xx = x > 0 ? x - 1 : 0; xx <= std::min(cols - 1, x + 1); ++xx) win[m++] = view[yy * cols + xx];
            med[y * cols + x] = median_of(win.data(), m);
        }
    for (std::size_t k = 0; k < n; ++k) diff[k] = std::abs(view[k] - med[k]);
    // Robust sigma: 1.4826 x the median absolute difference is the standard deviation for
    // Gaussian differences, and a few zingers barely move it.
    std::vector<float> tmp(diff);
    out.sigma = 1.4826 * static_cast<double>(median_of(tmp.data(), n));
    out.threshold = std::max(o.threshold * out.sigma, o.min_difference);
    for (std::size_t k = 0; k < n; ++k)
        if (static_cast<double>(diff[k]) > out.threshold) {
            view[k] = med[k];
            ++out.replaced;
        }
    return out;
}

std::size_t remove_stripes_sorting(std::vector<float>& stack, std::size_t views, std::size_t rows, std::size_t cols,
                                   const RingOptions& o) {
    constexpr const char* where = "remove_stripes_sorting";
    if (stack.size() != views * rows * cols)
        throw_error<ShapeError>(where, ": stack has ", stack.size(), " values; expected views*rows*cols = ", views * rows * cols);
    StageOptions check;
    check.rings = o;
    check.rings.enabled = true;
    validate_stage_options(check, cols, where);
    if (views == 0) return 0;
    const std::size_t half = o.size / 2;
    std::atomic<std::size_t> changed{0};
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, rows), [&](const tbb::blocked_range<std::size_t>& range) {
        // One sinogram s[view][col] of detector row r. Sorting each column along the views puts a
        // stripe (a column offset that is the same, or varies slowly, in every view) into the same
        // place of every sorted column, where a median across columns removes it; unsorting puts
        // the values back in their views (Vo et al. 2018, algorithm 3).
        std::vector<float> sorted(views * cols), filtered(views * cols), win(o.size);
        std::vector<std::size_t> order(views * cols), idx(views);
        for (std::size_t r = range.begin(); r != range.end(); ++r) {
            auto at = [&](std::size_t v, std::size_t c) -> float& { return stack[(v * rows + r) * cols + c]; };
            for (std::size_t c = 0; c < cols; ++c) {
                for (std::size_t v = 0; v < views; ++v) idx[v] = v;
                std::stable_sort(idx.begin(), idx.end(), [&](std::size_t a, std::size_t b) { return at(a, c) < at(b, c); });
                for (std::size_t k = 0; k < views; ++k) {
                    order[k * cols + c] = idx[k];
                    sorted[k * cols + c] = at(idx[k], c);
                }
            }
            // Median across columns, window `size`, edges mirrored (d c b a | a b c d | d c b a).
            for (std::size_t k = 0; k < views; ++k)
                for (std::size_t c = 0; c < cols; ++c) {
                    for (std::size_t j = 0; j < o.size; ++j) {
                        const std::ptrdiff_t q = static_cast<std::ptrdiff_t>(c + j) - static_cast<std::ptrdiff_t>(half);
                        const std::size_t qc = q < 0 ? static_cast<std::size_t>(-q - 1)
                                               : static_cast<std::size_t>(q) >= cols ? 2 * cols - static_cast<std::size_t>(q) - 1
                                                                                    : static_cast<std::size_t>(q);
                        win[j] = sorted[k * cols + qc];
                    }
                    filtered[k * cols + c] = median_of(win.data(), o.size);
                }
            std::size_t local = 0;
            for (std::size_t k = 0; k < views; ++k)
                for (std::size_t c = 0; c < cols; ++c) {
                    float& dst = at(order[k * cols + c], c);
                    const float v = filtered[k * cols + c];
                    if (v != dst) ++local;
                    dst = v;
                }
            changed += local;
        }
    });
    return changed.load();
}

void validate_stage_options(const StageOptions& o, std::size_t cols, const std::string& where) {
    if (o.zingers.enabled) {
        if (!(o.zingers.threshold > 0.0) || !std::isfinite(o.zingers.threshold))
            throw_error<InvalidArgument>(where, ": preprocess.zingers.threshold is ", o.zingers.threshold,
                                         "; expected a finite number of robust sigmas > 0 (e.g. 6)");
        if (!(o.zingers.min_difference >= 0.0) || !std::isfinite(o.zingers.min_difference))
            throw_error<InvalidArgument>(where, ": preprocess.zingers.min_difference is ", o.zingers.min_difference,
                                         "; expected a finite line-integral difference >= 0");
    }
    if (o.rings.enabled && (o.rings.size < 3 || o.rings.size % 2 == 0 || o.rings.size > cols))
        throw_error<InvalidArgument>(where, ": preprocess.rings.size is ", o.rings.size,
                                     "; expected an odd median window of 3 .. ", cols, " columns (the detector's width)");
}

}  // namespace d2vr
