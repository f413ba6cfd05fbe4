// SPDX-License-Identifier: GPL-3.0-or-later
// Flat/dark correction, -log, dead-pixel filling, crop and bin of projection views.
#include <d2vr/error.hpp>
#include <d2vr/preprocess.hpp>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <mutex>

namespace d2vr {

void CorrectionCounts::merge(const CorrectionCounts& o) {
    const bool first = values == 0;
    values += o.values;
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

void flat_dark_correct(float* view, const float* flat, const float* dark, const std::uint8_t* dead_in,
                       std::size_t rows, std::size_t cols, CorrectionCounts& counts, const char* where) {
    const std::size_t n = rows * cols;
    std::vector<std::uint8_t> own;
    const std::uint8_t* dead = dead_in;
    if (!dead) {
        own = dead_pixel_mask(flat, dark, rows, cols, 1.0, where);
        dead = own.data();
    }
    // Pass 1: ratios, the smallest positive one (the floor for ratios <= 0) and the largest.
    double min_pos = std::numeric_limits<double>::infinity(), max_r = -std::numeric_limits<double>::infinity();
    std::size_t dead_count = 0;
    for (std::size_t k = 0; k < n; ++k) {
        if (dead[k]) {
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
    // Pass 2: -log, clamping ratios <= 0 to the floor (counted, never silent).
    const float floor_r = static_cast<float>(min_pos);
    std::size_t clamped = 0, above = 0;
    for (std::size_t k = 0; k < n; ++k) {
        if (dead[k]) continue;
        float r = view[k];
        if (!(r > 0.0f)) {
            r = floor_r;
            ++clamped;
        } else if (r > 1.0f) {
            ++above;
        }
        view[k] = -std::log(r);
    }
    std::size_t filled = 0;
    if (dead_count > 0)
        for (std::size_t y = 0; y < rows; ++y) filled += fill_row(view + y * cols, dead + y * cols, cols);
    CorrectionCounts c;
    c.values = n;
    c.clamped_ratios = clamped;
    c.ratios_above_one = above;
    c.dead_pixels = dead_count;
    c.filled_values = filled;
    c.min_ratio = dead_count < n ? min_pos : 0.0;
    c.max_ratio = dead_count < n ? max_r : 0.0;
    counts.merge(c);
}

CorrectionCounts flat_dark_correct_stack(std::vector<float>& stack, std::size_t views, std::size_t rows,
                                         std::size_t cols, const std::vector<float>& flat,
                                         const std::vector<float>& dark, double max_dead_fraction) {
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
            flat_dark_correct(stack.data() + i * n, flat.data(), dk, dead.data(), rows, cols, local, where);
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

}  // namespace d2vr
