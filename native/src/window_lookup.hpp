// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// Window look-ups: the parallel-beam, linear, float32 value loop (the case of every default
// render: accumulate_chunk_shared_rows<linear, float>) written with AVX2 intrinsics, eight points
// per vector, so that most bilinear look-ups need no gather.
//
// Why: the eight points of a vector are neighbours (a wavefront round lists a tile's rays in
// pixel order and a ray's samples in order, and in_z_order sorts each chunk by z, i.e. by row),
// so in every view they project within a few texels of each other. Where the eight share their
// row pair (z alone picks it, once per point for all views) and their base columns lie within
// kWindow - 2 of the smallest, one unaligned 8-float load per row and lane permutes (vpermps)
// give every lane its four texels; where they lie on two neighbouring row pairs, three row loads
// and blends do; otherwise the texels come from 64-bit pair gathers. Both branches feed the same
// arithmetic, so a point's value never depends on its neighbours, and it equals the vectorised
// loop's (tests/native/window_lookup_test.cpp). Measured on Zen 3, a permute and its bookkeeping
// cost about what a gathered element does: most of the gain is the row order's shared cache
// lines (docs/performance.md, "Window look-ups").
#include "sampler_geometry.hpp"

#include <d2vr/field.hpp>
#include <d2vr/projection_model.hpp>

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <vector>

#if defined(__AVX2__) && defined(__FMA__)
#define D2VR_WINDOW_LOOKUP 1
#include <immintrin.h>
#endif

namespace d2vr::sampler {

/// What window_values did, for its test: look-ups (points x views, padding lanes included)
/// answered from windows (of them, from windows over two rows) and from gathers.
struct WindowCounts {
    std::size_t windowed = 0, two_rows = 0, gathered = 0;
};

#if defined(D2VR_WINDOW_LOOKUP)
constexpr bool kWindowLookup = true;
constexpr int kWindow = 8;  // floats per row window (one ymm)

namespace window_detail {

inline __m256i lane_min(__m256i a) {
    a = _mm256_min_epi32(a, _mm256_permute2x128_si256(a, a, 1));
    a = _mm256_min_epi32(a, _mm256_shuffle_epi32(a, 0x4e));
    return _mm256_min_epi32(a, _mm256_shuffle_epi32(a, 0xb1));
}

// Texels q[idx] and q[idx + 1] of eight lanes through four 64-bit gathers (little-endian: the
// low float of each element is q[idx]).
inline void gather_pairs(const float* q, __m256i idx, __m256& lo, __m256& hi) {
    const auto* base = reinterpret_cast<const long long*>(q);
    const __m256 a = _mm256_castsi256_ps(_mm256_i32gather_epi64(base, _mm256_castsi256_si128(idx), 4));
    const __m256 b = _mm256_castsi256_ps(_mm256_i32gather_epi64(base, _mm256_extracti128_si256(idx, 1), 4));
    // a = [l0 h0 l1 h1 | l2 h2 l3 h3], b = [l4 h4 l5 h5 | l6 h6 l7 h7]
    lo = _mm256_castpd_ps(_mm256_permute4x64_pd(_mm256_castps_pd(_mm256_shuffle_ps(a, b, 0x88)), 0xd8));
    hi = _mm256_castpd_ps(_mm256_permute4x64_pd(_mm256_castps_pd(_mm256_shuffle_ps(a, b, 0xdd)), 0xd8));
}

}  // namespace window_detail

/// The lanes of up to kChunk points, eight to a vector (padding lanes repeat the last point, so
/// they never break a group's window): their xy, shared row weights and row offsets, each lane's
/// miss count and double sum, and per group of eight the rows spanned beyond the lowest (0, 1,
/// more) and the lowest row offset.
struct WindowLanes {
    static constexpr std::size_t L = 8;
    static constexpr std::size_t G = (kChunk + L - 1) / L;
    alignas(32) float px[G * L], py[G * L], wv0[G * L], wv1[G * L];
    alignas(32) int row_base[G * L], miss[G * L];
    alignas(32) double total[G * L];
    int row_span[G], low_row[G];
    std::size_t groups = 0;

    /// Lanes for points p[3 * idx[k]] (k < n, 1 <= n <= kChunk), sums starting at total0[idx[k]]
    /// and misses at miss0[idx[k]] (null: 0).
    void load(const Geometry1& g, const AffineView<float>& a0, const float* p, const std::uint8_t* idx, std::size_t n,
              const double* total0, const int* miss0) {
        groups = (n + L - 1) / L;
        const int pitch = static_cast<int>(g.pitch);
        for (std::size_t k = 0; k < groups * L; ++k) {
            const std::size_t src = idx ? idx[std::min(k, n - 1)] : std::min(k, n - 1);
            const float* pk = p + 3 * src;
            px[k] = pk[0];
            py[k] = pk[1];
            float w[2];
            row_base[k] = shared_rows_at<Interpolation::linear, 2>(g, a0, pk[2], w, miss[k]);
            if (miss0) miss[k] |= miss0[src];
            wv0[k] = w[0];
            wv1[k] = w[1];
            total[k] = total0 ? total0[src] : 0.0;
        }
        for (std::size_t j = 0; j < groups; ++j) {
            int lo = row_base[j * L], hi = lo;
            for (std::size_t l = 1; l < L; ++l) lo = std::min(lo, row_base[j * L + l]), hi = std::max(hi, row_base[j * L + l]);
            low_row[j] = lo;
            row_span[j] = hi == lo ? 0 : hi == lo + pitch ? 1 : 2;
        }
    }
};

/// Adds views [i0, i1) into the lanes' sums (float within blocks of kViewBlock views counted from
/// view 0, flushed into double at each block's end and at i1: i0 and i1 on block boundaries or
/// the last view give the one-pass sums bit for bit) and their misses.
inline void window_views(const Geometry1& g, const std::vector<ViewMatrix>& mats, const std::vector<float>& weights,
                         std::size_t i0, std::size_t i1, WindowLanes& ln, WindowCounts* counts) {
    using namespace window_detail;
    constexpr std::size_t L = WindowLanes::L;
    const std::size_t groups = ln.groups;
    float* const px = ln.px;
    float* const py = ln.py;
    int* const miss = ln.miss;
    const int pitch = static_cast<int>(g.pitch);
    alignas(32) float acc[WindowLanes::G * L] = {};
    std::size_t windowed = 0, two_rows = 0, gathered = 0;
    const int max_bu = g.max_base_u;
    // A window at column m reads m .. m + kWindow - 1 of its row: it stays in the row.
    const int max_window_start = pitch - kWindow;
    const __m256 zero = _mm256_setzero_ps(), one = _mm256_set1_ps(1.0f), cols = _mm256_set1_ps(g.cols);
    const __m256 half = _mm256_set1_ps(0.5f), apron = _mm256_set1_ps(g.apron_u);
    const __m256i izero = _mm256_setzero_si256(), imax = _mm256_set1_epi32(max_bu);
    const __m256i ione = _mm256_set1_epi32(1), ispan = _mm256_set1_epi32(kWindow - 2);
    for (std::size_t i = i0; i < i1; ++i) {
        const AffineView<float> view(mats[i]);
        const __m256 w = _mm256_set1_ps(weights[i]);
        const __m256 ux = _mm256_set1_ps(view.u_x), uy = _mm256_set1_ps(view.u_y), uc = _mm256_set1_ps(view.u_c);
        const float* q = g.q + i * g.view_stride;
        for (std::size_t j = 0; j < groups; ++j) {
            const std::size_t k = j * L;
            const __m256 x = _mm256_load_ps(px + k), y = _mm256_load_ps(py + k);
            const __m256 u = _mm256_add_ps(_mm256_fmadd_ps(ux, x, _mm256_mul_ps(uy, y)), uc);
            const __m256 out_of = _mm256_or_ps(_mm256_cmp_ps(u, zero, _CMP_LT_OQ), _mm256_cmp_ps(u, cols, _CMP_GT_OQ));
            __m256i m = _mm256_load_si256(reinterpret_cast<const __m256i*>(miss + k));
            m = _mm256_or_si256(m, _mm256_and_si256(_mm256_castps_si256(out_of), ione));
            _mm256_store_si256(reinterpret_cast<__m256i*>(miss + k), m);
            // Index space as in accumulate_chunk_shared_rows: s = u - 0.5 + apron.
            const __m256 su = _mm256_add_ps(_mm256_sub_ps(u, half), apron);
            const __m256 fu0 = _mm256_floor_ps(su);
            const __m256 fu = _mm256_sub_ps(su, fu0);
            const __m256i bu = _mm256_min_epi32(_mm256_max_epi32(_mm256_cvttps_epi32(fu0), izero), imax);
            __m256 q00, q01, q10, q11;  // row r at bu, bu + 1; row r + 1 at bu, bu + 1
            const __m256i mn = lane_min(bu);
            const int m0 = _mm256_cvtsi256_si32(mn);
            const __m256i rel = _mm256_sub_epi32(bu, mn);
            const bool fits = m0 <= max_window_start &&
                              _mm256_testz_si256(_mm256_cmpgt_epi32(rel, ispan), _mm256_cmpgt_epi32(rel, ispan));
            if (fits && ln.row_span[j] == 0) {
                const float* r0 = q + ln.low_row[j] + m0;
                const __m256 a = _mm256_loadu_ps(r0), b = _mm256_loadu_ps(r0 + pitch);
                const __m256i rel1 = _mm256_add_epi32(rel, ione);
                q00 = _mm256_permutevar8x32_ps(a, rel);
                q01 = _mm256_permutevar8x32_ps(a, rel1);
                q10 = _mm256_permutevar8x32_ps(b, rel);
                q11 = _mm256_permutevar8x32_ps(b, rel1);
                ++windowed;
            } else if (fits && ln.row_span[j] == 1) {
                // Lanes on the lowest row or the next: three row windows, each lane's two rows
                // chosen by blends.
                const float* r0 = q + ln.low_row[j] + m0;
                const __m256 a = _mm256_loadu_ps(r0), b = _mm256_loadu_ps(r0 + pitch), c = _mm256_loadu_ps(r0 + 2 * pitch);
                const __m256i rel1 = _mm256_add_epi32(rel, ione);
                const __m256 up = _mm256_castsi256_ps(_mm256_cmpgt_epi32(
                    _mm256_load_si256(reinterpret_cast<const __m256i*>(ln.row_base + k)), _mm256_set1_epi32(ln.low_row[j])));
                const __m256 b0 = _mm256_permutevar8x32_ps(b, rel), b1 = _mm256_permutevar8x32_ps(b, rel1);
                q00 = _mm256_blendv_ps(_mm256_permutevar8x32_ps(a, rel), b0, up);
                q01 = _mm256_blendv_ps(_mm256_permutevar8x32_ps(a, rel1), b1, up);
                q10 = _mm256_blendv_ps(b0, _mm256_permutevar8x32_ps(c, rel), up);
                q11 = _mm256_blendv_ps(b1, _mm256_permutevar8x32_ps(c, rel1), up);
                ++windowed, ++two_rows;
            } else {
                const __m256i idx =
                    _mm256_add_epi32(_mm256_load_si256(reinterpret_cast<const __m256i*>(ln.row_base + k)), bu);
                gather_pairs(q, idx, q00, q01);
                gather_pairs(q + pitch, idx, q10, q11);
                ++gathered;
            }
            // The kernel's weights (1 - f, f) per row, then the rows' (wv0, wv1), as row_dot does.
            const __m256 wu0 = _mm256_sub_ps(one, fu);
            const __m256 r0 = _mm256_fmadd_ps(fu, q01, _mm256_mul_ps(wu0, q00));
            const __m256 r1 = _mm256_fmadd_ps(fu, q11, _mm256_mul_ps(wu0, q10));
            const __m256 val = _mm256_fmadd_ps(_mm256_load_ps(ln.wv1 + k), r1, _mm256_mul_ps(_mm256_load_ps(ln.wv0 + k), r0));
            _mm256_store_ps(acc + k, _mm256_fmadd_ps(w, val, _mm256_load_ps(acc + k)));
        }
        if ((i + 1) % kViewBlock == 0 || i + 1 == i1) {
            for (std::size_t k = 0; k < groups * L; ++k) ln.total[k] += acc[k], acc[k] = 0.0f;
        }
    }
    if (counts) counts->windowed += windowed * L, counts->two_rows += two_rows * L, counts->gathered += gathered * L;
}

/// Whether views [i0, i1) miss any lane's point (u off the detector), computed as window_views
/// computes u; ORed into the lanes' misses.
inline void window_misses(const std::vector<ViewMatrix>& mats, const Geometry1& g, std::size_t i0, std::size_t i1,
                          WindowLanes& ln) {
    constexpr std::size_t L = WindowLanes::L;
    const __m256 zero = _mm256_setzero_ps(), cols = _mm256_set1_ps(g.cols);
    for (std::size_t j = 0; j < ln.groups; ++j) {
        const std::size_t k = j * L;
        const __m256 x = _mm256_load_ps(ln.px + k), y = _mm256_load_ps(ln.py + k);
        __m256 out_of = _mm256_setzero_ps();
        for (std::size_t i = i0; i < i1; ++i) {
            const AffineView<float> view(mats[i]);
            const __m256 u = _mm256_add_ps(
                _mm256_fmadd_ps(_mm256_set1_ps(view.u_x), x, _mm256_mul_ps(_mm256_set1_ps(view.u_y), y)),
                _mm256_set1_ps(view.u_c));
            out_of = _mm256_or_ps(out_of, _mm256_or_ps(_mm256_cmp_ps(u, zero, _CMP_LT_OQ), _mm256_cmp_ps(u, cols, _CMP_GT_OQ)));
        }
        const int bits = _mm256_movemask_ps(out_of);
        for (std::size_t l = 0; l < L; ++l) ln.miss[k + l] |= (bits >> l) & 1;
    }
}

/// sum_i w_i Q_i(u_i(x, y), v(z)) for `n <= kChunk` points of a parallel-beam field with linear
/// float32 tables, as accumulate_chunk_shared_rows computes it (NaN where a view misses).
inline void window_values(const Geometry1& g, const std::vector<ViewMatrix>& mats, const std::vector<float>& weights,
                          const float* p, std::size_t n, float* out, WindowCounts* counts = nullptr) {
    WindowLanes ln;
    ln.load(g, AffineView<float>(mats[0]), p, nullptr, n, nullptr, nullptr);
    window_views(g, mats, weights, 0, mats.size(), ln, counts);
    for (std::size_t k = 0; k < n; ++k) out[k] = ln.miss[k] ? kNaN : static_cast<float>(ln.total[k]);
}

/// window_values for sign tests against value classes (value_classes.hpp, view_stages.hpp): after
/// the views of stage j (ends[j]), a point whose sum plus the bound [rest[2j], rest[2j + 1]]
/// (rest + 2 T k for point k) of the views still to come lies wholly in one class's range gets that
/// class's proxy instead of its value, or NaN if a later view misses it; every other point its
/// value, bit for bit. Returns the (point, view) terms it summed.
inline std::size_t window_values_sided(const Geometry1& g, const std::vector<ViewMatrix>& mats,
                                const std::vector<float>& weights, const float* p, std::size_t n, const float* rest,
                                const std::vector<std::size_t>& ends, const ValueClasses& classes, float* out) {
    const std::size_t views = mats.size(), T = ends.size();
    const AffineView<float> a0(mats[0]);
    alignas(32) double total[kChunk];
    alignas(32) int miss[kChunk];
    std::uint8_t live[kChunk], decided[kChunk];
    std::size_t nlive = n;
    for (std::size_t k = 0; k < n; ++k) live[k] = std::uint8_t(k), total[k] = 0.0, miss[k] = 0;
    // A class's range has float ends, so a double sum inside it rounds to a float inside it. The
    // double sums of at most views / kViewBlock block sums err by far less than 2^-40 of their
    // magnitudes.
    WindowLanes ln;
    std::size_t i0 = 0, terms = 0;
    for (std::size_t s = 0; s <= T && nlive > 0; ++s) {
        const std::size_t i1 = s < T ? ends[s] : views;
        ln.load(g, a0, p, live, nlive, total, miss);
        window_views(g, mats, weights, i0, i1, ln, nullptr);
        terms += nlive * (i1 - i0);
        std::size_t kept = 0, ndecided = 0;
        for (std::size_t l = 0; l < nlive; ++l) {
            const std::size_t k = live[l];
            total[k] = ln.total[l];
            miss[k] = ln.miss[l];
            if (s == T || miss[k]) {
                out[k] = miss[k] ? kNaN : static_cast<float>(total[k]);
                continue;
            }
            const float* r = rest + 2 * T * k + 2 * s;
            const double slack = 0x1p-40 * (std::abs(total[k]) + std::abs(double(r[0])) + std::abs(double(r[1])));
            const int c = classes.find(total[k] + double(r[0]) - slack, total[k] + double(r[1]) + slack);
            if (c >= 0) out[k] = classes.proxy[std::size_t(c)], decided[ndecided++] = std::uint8_t(k);
            else live[kept++] = std::uint8_t(k);
        }
        if (ndecided > 0) {  // a view still to come that misses a decided point makes it NaN
            WindowLanes dl;
            dl.load(g, a0, p, decided, ndecided, nullptr, nullptr);
            window_misses(mats, g, i1, views, dl);
            for (std::size_t l = 0; l < ndecided; ++l)
                if (dl.miss[l]) out[decided[l]] = kNaN;
        }
        nlive = kept;
        i0 = i1;
    }
    return terms;
}
#else
constexpr bool kWindowLookup = false;
// Declared so that the sampler's `if constexpr (kWindowLookup)` branch compiles; never defined,
// never called without AVX2.
void window_values(const Geometry1& g, const std::vector<ViewMatrix>& mats, const std::vector<float>& weights,
                   const float* p, std::size_t n, float* out, WindowCounts* counts = nullptr);
std::size_t window_values_sided(const Geometry1& g, const std::vector<ViewMatrix>& mats,
                                const std::vector<float>& weights, const float* p, std::size_t n, const float* rest,
                                const std::vector<std::size_t>& ends, const ValueClasses& classes, float* out);
#endif

}  // namespace d2vr::sampler
