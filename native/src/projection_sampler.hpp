// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// The D2VR sampler's loops (ProjectionField::values / gradients), templated on the table storage
// S (float or std::uint16_t halves); each storage is compiled in a file of its own
// (projection_sampler_float32.cpp, _float16.cpp) so it gets its own code-generation options.
// A sample costs one gather-and-accumulate per view, so the loop is organised for it: points in
// chunks of kChunk, views outermost, the chunk's points innermost (vectorised: clamps as min/max,
// gathers from one view's table that stays in cache), float partial sums per block of kViewBlock
// views flushed into double (float alone loses ~sqrt(K) eps of the sum of magnitudes, which
// matters at K in the thousands).
#include <d2vr/field.hpp>
#include <d2vr/half.hpp>
#include <d2vr/interpolation.hpp>
#include <d2vr/projection_model.hpp>

#include "sampler_geometry.hpp"
#include "window_lookup.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <type_traits>
#include <vector>

namespace d2vr::sampler {

// sum_b wu[b] Q[k + b] over a kernel row of T taps, in the order b = 0, 1, ... (so every storage
// and load width gives the same float arithmetic). Neighbouring taps of a row lie side by side
// in the tables, so they are loaded together: float, 64-bit loads of two floats (the low one
// first, little-endian), which the vectoriser turns into 64-bit gathers, one element per tap
// pair instead of two (native/CMakeLists.txt lets GCC use those gathers on every tuning); half,
// 32-bit loads of two halves (x86 has no 16-bit gather); the half tables carry kHalfPad halves
// past their end for the last load.
constexpr std::size_t kHalfPad = 2;
static_assert(std::endian::native == std::endian::little, "row_dot reads the low element of a wide load first");
#if defined(__AVX2__)
constexpr bool kPairLoads = true;
#else
constexpr bool kPairLoads = false;
#endif
template <int T>
inline float row_dot(const float* wu, const float* q, int k) {
    float r = 0.0f;
    // Without AVX2 (the wheel's x86-64-v2) there are no gathers to save: the loop as it was.
    if constexpr (T == 1 || !kPairLoads) {
        for (int b = 0; b < T; ++b) r += wu[b] * q[k + b];
    } else {
        for (int b = 0; b < T; b += 2) {
            std::uint64_t two;
            std::memcpy(&two, q + k + b, sizeof two);
            r += wu[b] * std::bit_cast<float>(static_cast<std::uint32_t>(two));
            r += wu[b + 1] * std::bit_cast<float>(static_cast<std::uint32_t>(two >> 32));
        }
    }
    return r;
}
template <int T>
inline float row_dot(const float* wu, const std::uint16_t* q, int k) {
    float r = 0.0f;
    for (int b = 0; b < T; b += 2) {
        std::uint32_t two;
        std::memcpy(&two, q + k + b, sizeof two);
        r += wu[b] * half_to_float(static_cast<std::uint16_t>(two & 0xffffu));
        if constexpr (T > 1) r += wu[b + 1] * half_to_float(static_cast<std::uint16_t>(two >> 16));
    }
    return r;
}

// The storage's tables of view i (S = float or std::uint16_t).
template <class S>
const S* q_of(const Geometry1& g, std::size_t i) {
    if constexpr (std::is_same_v<S, float>) return g.q + i * g.view_stride;
    else return g.qh + i * g.view_stride;
}
template <class S>
const S* dq_of(const Geometry1& g, std::size_t i) {
    if constexpr (std::is_same_v<S, float>) return g.dq ? g.dq + i * g.view_stride : nullptr;
    else return g.dqh ? g.dqh + i * g.view_stride : nullptr;
}
// View i's weight times the storage's scale (float32: the weight itself, bit for bit).
template <class S>
float scaled_weight(const Geometry1& g, const std::vector<float>& weights, std::size_t i) {
    if constexpr (std::is_same_v<S, float>) return weights[i];
    else return weights[i] * g.scale_q[i];
}

// Accumulates sum_i w_i Q_i(u_i, v_i) (or the gradient) over the views for `n <= kChunk` points.
// Mode 0: value into out[n]; mode 1: gradient into out[3n]. Points some view misses get NaN.
template <Interpolation I, int Mode, class S>
void accumulate_chunk(const Geometry1& g, const std::vector<ViewMatrix>& mats, const std::vector<float>& weights,
                      const float* p, std::size_t n, float* out) {
    constexpr int T = I == Interpolation::nearest ? 1 : I == Interpolation::linear ? 2 : 4;
    constexpr int first = T == 4 ? -1 : 0;
    constexpr int C = Mode == 0 ? 1 : 3;
    alignas(64) float px[kChunk], py[kChunk], pz[kChunk];
    alignas(64) float acc[C][kChunk];
    alignas(64) int miss[kChunk];
    double total[C][kChunk];
    for (std::size_t k = 0; k < n; ++k) {
        px[k] = p[3 * k];
        py[k] = p[3 * k + 1];
        pz[k] = p[3 * k + 2];
        miss[k] = 0;
        for (int c = 0; c < C; ++c) total[c][k] = 0.0, acc[c][k] = 0.0f;
    }
    const std::size_t views = mats.size();
    for (std::size_t i = 0; i < views; ++i) {
        // Hoisted into a local: the vectoriser will not gather through references into `mats`.
        const AffineView<float> view(mats[i]);
        // Mode 1 scales dQ/du and Q apart (their own scales under float16).
        const float w = Mode == 0 ? scaled_weight<S>(g, weights, i) : weights[i];
        const S* __restrict q = q_of<S>(g, i);
        const S* __restrict dq = Mode == 1 && dq_of<S>(g, i) ? dq_of<S>(g, i) : q;
        const int pitch = static_cast<int>(g.pitch);
        const float cols = g.cols, rows = g.rows, au = g.apron_u, av = g.apron_v;
        const int max_bu = g.max_base_u, max_bv = g.max_base_v;
        // No `omp simd` here: GCC then privatises the tap-weight arrays to memory and gives up.
        for (std::size_t k = 0; k < n; ++k) {
            const float u = view.u(px[k], py[k], pz[k]);
            const float v = view.v(px[k], py[k], pz[k]);
            miss[k] += static_cast<int>(u < 0.0f) | static_cast<int>(u > cols) | static_cast<int>(v < 0.0f) |
                       static_cast<int>(v > rows);
            // Index space: stored sample j sits at s = j; a pixel centre u = c + 0.5 is s = c + apron.
            float su = u - 0.5f + au, sv = v - 0.5f + av;
            if constexpr (I == Interpolation::nearest) su += 0.5f, sv += 0.5f;
            const float fu0 = std::floor(su), fv0 = std::floor(sv);
            const float fu = su - fu0, fv = sv - fv0;
            const int bu = std::min(std::max(static_cast<int>(fu0) + first, 0), max_bu);
            const int bv = std::min(std::max(static_cast<int>(fv0) + first, 0), max_bv);
            float wu[T], wv[T], dwv[T];
            detail::kernel_weights<I>(fu, wu, nullptr);
            detail::kernel_weights<I>(fv, wv, Mode == 1 ? dwv : nullptr);
            const int base = bv * pitch + bu;
            if constexpr (Mode == 0) {
                float val = 0.0f;
                for (int a = 0; a < T; ++a) val += wv[a] * row_dot<T>(wu, q, base + a * pitch);
                acc[0][k] += w * val;
            } else {
                float qu = 0.0f, qv = 0.0f;
                for (int a = 0; a < T; ++a) {
                    const float r = row_dot<T>(wu, q, base + a * pitch);
                    const float dr = row_dot<T>(wu, dq, base + a * pitch);
                    qv += dwv[a] * r;
                    qu += wv[a] * dr;
                }
                if constexpr (!std::is_same_v<S, float>) qv *= g.scale_q[i], qu *= g.scale_dq[i];
                // grad f += w (dQ/du grad u + dQ/dv grad v); grad u, grad v are the matrix rows.
                acc[0][k] += w * (qu * view.u_x + qv * view.v_x);
                acc[1][k] += w * (qu * view.u_y + qv * view.v_y);
                acc[2][k] += w * (qu * view.u_z + qv * view.v_z);
            }
        }
        if ((i + 1) % kViewBlock == 0 || i + 1 == views) {
            for (int c = 0; c < C; ++c)
                for (std::size_t k = 0; k < n; ++k) total[c][k] += acc[c][k], acc[c][k] = 0.0f;
        }
    }
    for (std::size_t k = 0; k < n; ++k)
        for (int c = 0; c < C; ++c) out[C * k + c] = miss[k] ? kNaN : static_cast<float>(total[c][k]);
}

// Cone beam (projective views), values only: per view u = uw / w, v = vw / w and the FDK
// distance weight 1 / w^2 (projection_model.hpp's ProjectiveView); a point behind a source
// (w <= 0) is a miss. A function of its own so the affine loops above stay as they were.
template <Interpolation I, class S>
void accumulate_chunk_projective(const Geometry1& g, const std::vector<ViewMatrix>& mats,
                                 const std::vector<float>& weights, const float* p, std::size_t n, float* out) {
    constexpr int T = I == Interpolation::nearest ? 1 : I == Interpolation::linear ? 2 : 4;
    constexpr int first = T == 4 ? -1 : 0;
    alignas(64) float px[kChunk], py[kChunk], pz[kChunk], acc[kChunk];
    alignas(64) int miss[kChunk];
    double total[kChunk];
    for (std::size_t k = 0; k < n; ++k) {
        px[k] = p[3 * k];
        py[k] = p[3 * k + 1];
        pz[k] = p[3 * k + 2];
        miss[k] = 0;
        total[k] = 0.0;
        acc[k] = 0.0f;
    }
    const std::size_t views = mats.size();
    for (std::size_t i = 0; i < views; ++i) {
        // The index-space offsets (s = u - 0.5 + apron, + 0.5 for nearest) folded into the rows:
        // s w = (u row + off w row) . x, so s = that * (1 / w) with no adds per sample.
        const ProjectiveView<float> view(mats[i]);
        const float wi = scaled_weight<S>(g, weights, i);
        const S* __restrict q = q_of<S>(g, i);
        const int pitch = static_cast<int>(g.pitch);
        const float half = I == Interpolation::nearest ? 0.0f : 0.5f;
        const float ou = g.apron_u - half, ov = g.apron_v - half;
        const float sux = view.u_x + ou * view.w_x, suy = view.u_y + ou * view.w_y, suz = view.u_z + ou * view.w_z,
                    suc = view.u_c + ou * view.w_c;
        const float svx = view.v_x + ov * view.w_x, svy = view.v_y + ov * view.w_y, svz = view.v_z + ov * view.w_z,
                    svc = view.v_c + ov * view.w_c;
        const float su_hi = g.cols + ou, sv_hi = g.rows + ov;
        const int max_bu = g.max_base_u, max_bv = g.max_base_v;
        for (std::size_t k = 0; k < n; ++k) {
            const float x = px[k], y = py[k], z = pz[k];
            const float w = view.w(x, y, z);
            const float inv = 1.0f / w;
            const float su = (sux * x + suy * y + suz * z + suc) * inv;
            const float sv = (svx * x + svy * y + svz * z + svc) * inv;
            miss[k] += static_cast<int>(!(w > 0.0f)) | static_cast<int>(su < ou) | static_cast<int>(su > su_hi) |
                       static_cast<int>(sv < ov) | static_cast<int>(sv > sv_hi);
            const float fu0 = std::floor(su), fv0 = std::floor(sv);
            const float fu = su - fu0, fv = sv - fv0;
            // The clamps also keep a miss's (discarded) reads inside the table, NaN u included.
            const int bu = std::min(std::max(static_cast<int>(fu0) + first, 0), max_bu);
            const int bv = std::min(std::max(static_cast<int>(fv0) + first, 0), max_bv);
            float wu[T], wv[T];
            detail::kernel_weights<I>(fu, wu, nullptr);
            detail::kernel_weights<I>(fv, wv, nullptr);
            const int base = bv * pitch + bu;
            float val = 0.0f;
            for (int a = 0; a < T; ++a) val += wv[a] * row_dot<T>(wu, q, base + a * pitch);
            acc[k] += wi * (inv * inv) * val;
        }
        if ((i + 1) % kViewBlock == 0 || i + 1 == views)
            for (std::size_t k = 0; k < n; ++k) total[k] += acc[k], acc[k] = 0.0f;
    }
    for (std::size_t k = 0; k < n; ++k) out[k] = miss[k] ? kNaN : static_cast<float>(total[k]);
}

// Values for geometries where every view maps z alone to the same row v (parallel beam): the
// row index and weights are computed once per point instead of once per view and point.
template <Interpolation I, class S>
void accumulate_chunk_shared_rows(const Geometry1& g, const std::vector<ViewMatrix>& mats,
                                  const std::vector<float>& weights, const float* p, std::size_t n, float* out) {
    constexpr int T = I == Interpolation::nearest ? 1 : I == Interpolation::linear ? 2 : 4;
    constexpr int first = T == 4 ? -1 : 0;
    alignas(64) float px[kChunk], py[kChunk], acc[kChunk];
    alignas(64) float wv[T][kChunk];
    alignas(64) int row_base[kChunk], miss[kChunk];
    double total[kChunk];
    const AffineView<float> a0(mats[0]);
    const int pitch = static_cast<int>(g.pitch);
    for (std::size_t k = 0; k < n; ++k) {
        px[k] = p[3 * k];
        py[k] = p[3 * k + 1];
        float w[T];
        row_base[k] = shared_rows_at<I, T>(g, a0, p[3 * k + 2], w, miss[k]);
        for (int a = 0; a < T; ++a) wv[a][k] = w[a];
        acc[k] = 0.0f;
        total[k] = 0.0;
    }
    const std::size_t views = mats.size();
    for (std::size_t i = 0; i < views; ++i) {
        const AffineView<float> view(mats[i]);
        const float w = scaled_weight<S>(g, weights, i);
        const S* __restrict q = q_of<S>(g, i);
        const float cols = g.cols, au = g.apron_u;
        const int max_bu = g.max_base_u;
        for (std::size_t k = 0; k < n; ++k) {
            const float u = view.u_xy(px[k], py[k]);
            miss[k] += static_cast<int>(u < 0.0f) | static_cast<int>(u > cols);
            float su = u - 0.5f + au;
            if constexpr (I == Interpolation::nearest) su += 0.5f;
            const float fu0 = std::floor(su);
            const int base = row_base[k] + std::min(std::max(static_cast<int>(fu0) + first, 0), max_bu);
            float wu[T];
            detail::kernel_weights<I>(su - fu0, wu, nullptr);
            float val = 0.0f;
            for (int a = 0; a < T; ++a) val += wv[a][k] * row_dot<T>(wu, q, base + a * pitch);
            acc[k] += w * val;
        }
        if ((i + 1) % kViewBlock == 0 || i + 1 == views)
            for (std::size_t k = 0; k < n; ++k) total[k] += acc[k], acc[k] = 0.0f;
    }
    for (std::size_t k = 0; k < n; ++k) out[k] = miss[k] ? kNaN : static_cast<float>(total[k]);
}

// Runs kernel(points, m, results) on a chunk's points in order of z, each point's C results
// written back to its own slot. Why: neighbouring lanes then share detector rows (z alone picks
// the row under parallel beam), so their look-ups share cache lines and window_values finds its
// windows; a wavefront round lists points by ray instead. The order is (z, index), so it is
// deterministic, and no point's value depends on it.
// The (z, index) keys of m points, sorted; the low 32 bits of key[k] are the k-th point's index.
inline void z_order(const float* p, std::size_t m, std::uint64_t* key) {
    for (std::size_t k = 0; k < m; ++k) {
        // float -> unsigned with the same order (negatives flipped); NaN z sorts last.
        const std::uint32_t b = std::bit_cast<std::uint32_t>(p[3 * k + 2]);
        const std::uint32_t ord = (b & 0x80000000u) ? ~b : (b | 0x80000000u);
        key[k] = (std::uint64_t(ord) << 32) | k;
    }
    std::sort(key, key + m);
}
template <int C, class Kernel>
void in_z_order(const float* p, std::size_t m, float* out, const Kernel& kernel) {
    std::uint64_t key[kChunk];
    z_order(p, m, key);
    alignas(64) float sp[3 * kChunk], so[C * kChunk];
    for (std::size_t k = 0; k < m; ++k) {
        const std::size_t src = static_cast<std::uint32_t>(key[k]);
        for (int a = 0; a < 3; ++a) sp[3 * k + a] = p[3 * src + a];
    }
    kernel(sp, m, so);
    for (std::size_t k = 0; k < m; ++k) {
        const std::size_t dst = static_cast<std::uint32_t>(key[k]);
        for (int c = 0; c < C; ++c) out[C * dst + c] = so[C * k + c];
    }
}

// Runs run(begin, end) over [0, n) in kChunk-sized pieces: inline for a few chunks, else on TBB
// (4 chunks a task).
template <class Run>
void over_chunks(std::size_t n, const Run& run) {
    if (n <= 4 * kChunk) {
        run(0, n);
        return;
    }
    const std::size_t chunks = (n + kChunk - 1) / kChunk;
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, chunks, 4), [&](const tbb::blocked_range<std::size_t>& r) {
        run(r.begin() * kChunk, std::min(n, r.end() * kChunk));
    });
}

template <int Mode, class S>
void accumulate(Interpolation interp, const Geometry1& g, const std::vector<ViewMatrix>& mats,
                const std::vector<float>& weights, const float* p, std::size_t n, float* out, bool shared_rows) {
    constexpr int C = Mode == 0 ? 1 : 3;
    auto chunk = [&](const float* cp, std::size_t m, float* co) {
        if constexpr (Mode == 0 && kWindowLookup && std::is_same_v<S, float>) {
            if (shared_rows && interp == Interpolation::linear) {
                window_values(g, mats, weights, cp, m, co);
                return;
            }
        }
        if (Mode == 0 && shared_rows) {
            switch (interp) {
                case Interpolation::nearest: accumulate_chunk_shared_rows<Interpolation::nearest, S>(g, mats, weights, cp, m, co); break;
                case Interpolation::linear: accumulate_chunk_shared_rows<Interpolation::linear, S>(g, mats, weights, cp, m, co); break;
                case Interpolation::catmull_rom: accumulate_chunk_shared_rows<Interpolation::catmull_rom, S>(g, mats, weights, cp, m, co); break;
                case Interpolation::bspline: accumulate_chunk_shared_rows<Interpolation::bspline, S>(g, mats, weights, cp, m, co); break;
            }
            return;
        }
        switch (interp) {
            case Interpolation::nearest: accumulate_chunk<Interpolation::nearest, Mode, S>(g, mats, weights, cp, m, co); break;
            case Interpolation::linear: accumulate_chunk<Interpolation::linear, Mode, S>(g, mats, weights, cp, m, co); break;
            case Interpolation::catmull_rom: accumulate_chunk<Interpolation::catmull_rom, Mode, S>(g, mats, weights, cp, m, co); break;
            case Interpolation::bspline: accumulate_chunk<Interpolation::bspline, Mode, S>(g, mats, weights, cp, m, co); break;
        }
    };
    auto run = [&](std::size_t begin, std::size_t end) {
        for (std::size_t s = begin; s < end; s += kChunk)
            in_z_order<C>(p + 3 * s, std::min(kChunk, end - s), out + C * s, chunk);
    };
    over_chunks(n, run);
}

// The projective sampler's chunks, on TBB as `accumulate` (a function of its own, so the affine
// one's code is what it was).
template <class S>
void accumulate_projective(Interpolation interp, const Geometry1& g, const std::vector<ViewMatrix>& mats,
                           const std::vector<float>& weights, const float* p, std::size_t n, float* out) {
    auto chunk = [&](const float* cp, std::size_t m, float* co) {
        switch (interp) {
            case Interpolation::nearest: accumulate_chunk_projective<Interpolation::nearest, S>(g, mats, weights, cp, m, co); break;
            case Interpolation::linear: accumulate_chunk_projective<Interpolation::linear, S>(g, mats, weights, cp, m, co); break;
            case Interpolation::catmull_rom: accumulate_chunk_projective<Interpolation::catmull_rom, S>(g, mats, weights, cp, m, co); break;
            case Interpolation::bspline: accumulate_chunk_projective<Interpolation::bspline, S>(g, mats, weights, cp, m, co); break;
        }
    };
    // Not in_z_order: under a cone it bought nothing (Shepp-Logan, 10 degrees, 180 views of 64²,
    // 256² image: iso / DVR / MIP frames within noise), its cost matching what it saved.
    auto run = [&](std::size_t begin, std::size_t end) {
        for (std::size_t s = begin; s < end; s += kChunk) chunk(p + 3 * s, std::min(kChunk, end - s), out + s);
    };
    over_chunks(n, run);
}

// The entry points ProjectionField calls, instantiated once per storage in its own file.
// values: f at n points (parallel beam's shared rows where `shared_rows`, the projective loop
// where `projective`); gradients: spectral grad f (3 n floats).
template <class S>
void values(Interpolation interp, const Geometry1& g, const std::vector<ViewMatrix>& mats,
            const std::vector<float>& weights, const float* p, std::size_t n, float* out, bool shared_rows,
            bool projective) {
    if (projective) accumulate_projective<S>(interp, g, mats, weights, p, n, out);
    else accumulate<0, S>(interp, g, mats, weights, p, n, out, shared_rows);
}
template <class S>
void gradients(Interpolation interp, const Geometry1& g, const std::vector<ViewMatrix>& mats,
               const std::vector<float>& weights, const float* p, std::size_t n, float* out) {
    accumulate<1, S>(interp, g, mats, weights, p, n, out, false);
}
// values for sign tests against value classes (window_values_sided; rest: 2 ends.size() floats a
// point): parallel beam's shared rows, linear float32 tables, AVX2 (ProjectionField::view_stages
// is empty elsewhere). Returns the (point, view) terms summed. Defined in
// projection_sampler_float32.cpp.
std::size_t values_sided(const Geometry1& g, const std::vector<ViewMatrix>& mats, const std::vector<float>& weights,
                  const float* p, std::size_t n, const float* rest, const std::vector<std::size_t>& ends,
                  const ValueClasses& classes, float* out);

extern template void values<float>(Interpolation, const Geometry1&, const std::vector<ViewMatrix>&,
                                   const std::vector<float>&, const float*, std::size_t, float*, bool, bool);
extern template void values<std::uint16_t>(Interpolation, const Geometry1&, const std::vector<ViewMatrix>&,
                                           const std::vector<float>&, const float*, std::size_t, float*, bool,
                                           bool);
extern template void gradients<float>(Interpolation, const Geometry1&, const std::vector<ViewMatrix>&,
                                      const std::vector<float>&, const float*, std::size_t, float*);
extern template void gradients<std::uint16_t>(Interpolation, const Geometry1&, const std::vector<ViewMatrix>&,
                                              const std::vector<float>&, const float*, std::size_t, float*);

}  // namespace d2vr::sampler
