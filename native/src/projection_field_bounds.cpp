// SPDX-License-Identifier: GPL-3.0-or-later
// The D2VR footprint bounds (the seed's Eq. 4-5): ProjectionField::range_over_cells, what its
// min-max octree's leaves hold.
//
// Why the bounds are conservative. A D2VR value is f(x) = sum_i w_i q_i(x) with q_i(x) the
// interpolated value of view i's table at (u_i(x), v_i(x)). For x in a cell C, (u_i, v_i) lies in
// the projection of C, i.e. inside the rectangle spanned by the projected corners (u and v are
// affine: project_range), and q_i reads only the table entries of the kernel taps of that
// rectangle. Let m_i, M_i be the min and max of those entries. With tap weights a_j b_k (tensor
// product, sum = 1):
//   - nearest, linear, B-spline (coefficients): a_j b_k >= 0, so q_i in [m_i, M_i] (convex hull).
//     For B-splines the table holds coefficients, not values; the hull of the coefficients still
//     bounds the value since the weights are non-negative and sum to 1.
//   - Catmull-Rom has negative lobes: per axis a_0 = -f(1-f)^2/2 <= 0, a_3 = -f^2(1-f)/2 <= 0,
//     a_1, a_2 >= 0, and sum_j |a_j| = 1 + f(1-f) <= 5/4. In 2-D S = sum |a_j b_k| <= 25/16. Split
//     the weights into positive part P and negative part N (P + N = 1, P - N = S): then
//     q = sum a_j b_k Q_jk >= P m + N M = m - |N| (M - m) with |N| = (S - 1)/2 <= 9/32, and
//     symmetrically q <= M + 9/32 (M - m).
// Then f(C) is within [sum_i w_i lo_i, sum_i w_i hi_i] (w_i > 0). Points outside some view's
// detector are outside the domain (NaN), so the rectangle is first clipped to the detector
// [0, U] x [0, V]; a cell that some view cannot see at all is empty. Rounding: see field_bounds.hpp.
//
// Work layout. Parallel beam (v depends on z only, u on x and y only) goes through one slab
// accumulator: a task per group of z-slabs runs over all views, so the slabs' accumulators stay in
// cache; per view a slab has one row range, reduced column-wise into a 1-D sparse table, and each
// (ix, iy) column one column range. The interpolation kernel only decides how rows reduce and how
// a column reads the table (TapsHull for any kernel, BilinearEnvelope exact for bilinear). Other
// affine views bound every cell on its own (per-row sparse tables, footprint rows looped).
// Tried and dropped: tightening leaves with f sampled exactly on a sub-lattice plus a Lipschitz
// bound L = sum_i w_i max|grad q_i|. L is a sum of absolute per-view slopes too, so on
// Marschner-Lobb it was ~10x the true slope and narrowed the bounds by < 10% at 64 samples per leaf;
// smaller leaves pay far better.
#include "field_bounds.hpp"

#include <d2vr/error.hpp>
#include <d2vr/projection_field.hpp>
#include <d2vr/projection_model.hpp>

#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <vector>

namespace d2vr {

namespace {

using detail::kInf;
using detail::kPixelWiden;
using detail::kSumMargin;
using detail::round_down;
using detail::round_up;

// Min and max over [a, b] of an array through a sparse table: t[l][i] = op over i .. i + 2^l - 1.
struct SparseMinMax {
    std::vector<std::vector<float>> mn, mx;
    void build(const float* lo, const float* hi, std::size_t n) {
        mn.assign(1, std::vector<float>(lo, lo + n));
        mx.assign(1, std::vector<float>(hi, hi + n));
        for (std::size_t span = 1; 2 * span <= n; span *= 2) {
            const auto& pm = mn.back();
            const auto& pM = mx.back();
            std::vector<float> a(n - 2 * span + 1), b(n - 2 * span + 1);
            for (std::size_t i = 0; i < a.size(); ++i) {
                a[i] = std::min(pm[i], pm[i + span]);
                b[i] = std::max(pM[i], pM[i + span]);
            }
            mn.push_back(std::move(a));
            mx.push_back(std::move(b));
        }
    }
    void query(std::size_t a, std::size_t b, float& lo, float& hi) const {
        const std::size_t len = b - a + 1;
        std::size_t l = 0;
        while ((std::size_t(2) << l) <= len) ++l;
        const std::size_t b2 = b + 1 - (std::size_t(1) << l);
        lo = std::min(mn[l][a], mn[l][b2]);
        hi = std::max(mx[l][a], mx[l][b2]);
    }
};

// Index range [first, last] of the table entries the kernel reads for index-space positions in
// [s_lo, s_hi] (s = u - 0.5 + apron), with the sampler's clamp of the base to [0, max_base].
void tap_range(double s_lo, double s_hi, Interpolation interp, long max_base, long& first, long& last) {
    const int taps = kernel_taps(interp), off = kernel_first_offset(interp);
    if (interp == Interpolation::nearest) s_lo += 0.5, s_hi += 0.5;
    const long b0 = std::clamp(long(std::floor(s_lo)) + off, 0L, max_base);
    const long b1 = std::clamp(long(std::floor(s_hi)) + off, 0L, max_base);
    first = b0;
    last = b1 + taps - 1;
}

// What the bounds read of the field, flattened once.
struct Footprints {
    const ProjectionField& field;
    const CellLattice& cells;
    Interpolation interp;
    std::size_t views, P, R;  // views, table pitch (columns), padded rows
    long max_base_u, max_base_v;
    double au, av, cols, rows;
    std::size_t levels;  // sparse-table levels over P columns
    explicit Footprints(const ProjectionField& f, const CellLattice& c)
        : field(f), cells(c), interp(f.options().interpolation), views(f.views()) {
        const ViewTable t0 = f.view_table(0, false);
        const int taps = kernel_taps(interp);
        P = t0.pitch;
        R = t0.rows_padded;
        max_base_u = long(P) - taps;
        max_base_v = long(R) - taps;
        au = double(t0.apron_u);
        av = double(t0.apron_v);
        cols = double(f.cols());
        rows = double(f.rows());
        levels = 1;
        while ((std::size_t(2) << (levels - 1)) <= P) ++levels;
    }
    double edge(int a, std::size_t e) const { return cells.edge(a, e); }
};

// Detector rows [v_lo, v_hi] a parallel-beam view sees for the z-slab [z_lo, z_hi] (v depends on
// z alone), widened against rounding and clipped to the detector; false if the slab misses it.
bool slab_rows(const AffineView<double>& a, double z_lo, double z_hi, double rows, double& v_lo, double& v_hi) {
    v_lo = a.v_z_only(z_lo);
    v_hi = a.v_z_only(z_hi);
    if (v_lo > v_hi) std::swap(v_lo, v_hi);
    v_lo = std::max(v_lo - kPixelWiden, 0.0);
    v_hi = std::min(v_hi + kPixelWiden, rows);
    return v_lo <= v_hi;
}

// The slab accumulator's scratch for one group of G z-slabs: the sums over views [column][slab]
// (float over a run of kFloatRun views, then added into double), the sparse table
// [level][column][slab] plus a sentinel block (+inf for min, -inf for max), the row envelope of
// one slab, and each slab's rounding margin (sum_i w_i max|Q_i| over its rows).
// The float runs: every term t_i = w_i b_i has |t_i| <= w_i margin_factor max|Q_i| (b_i a bound
// of view i's values), float(w_i) and the product or fma err by <= 2^-24 |t_i| each, each of the
// run's additions by <= 2^-24 of the run's sum of |t_i|: the run's sum errs by less than
// (kFloatRun + 2) 2^-24 of the margin's sum, which the leaves add to their margin (kRunMargin).
// (Against double sums per view: 23 % fewer instructions in the columns, 19 % in the whole
// accumulator; callgrind, 128 views of 64², depth 6.)
constexpr std::size_t kFloatRun = 32;
constexpr double kRunMargin = double(kFloatRun + 2) * 0x1p-24;
template <std::size_t G>
struct SlabGroup {
    std::vector<double> acc_lo, acc_hi;
    std::vector<float> run_lo, run_hi;
    std::vector<unsigned char> empty;  // per (ix, iy) column: some view misses it
    std::vector<float> tmin, tmax, emin, emax;
    std::size_t sentinel;
    double margin[G] = {};
    bool slab_empty[G] = {};
    SlabGroup(std::size_t nn, std::size_t levels, std::size_t P)
        : acc_lo(G * nn, 0.0), acc_hi(G * nn, 0.0), run_lo(G * nn, 0.0f), run_hi(G * nn, 0.0f), empty(nn, 0), tmin(G * levels * P + G, 0.0f),
          tmax(G * levels * P + G, 0.0f), emin(P), emax(P), sentinel(G * levels * P) {
        std::fill(tmin.begin() + std::ptrdiff_t(sentinel), tmin.end(), kInf);
        std::fill(tmax.begin() + std::ptrdiff_t(sentinel), tmax.end(), -kInf);
    }
    // Adds the float run into the double sums and restarts it.
    void flush() {
        for (std::size_t x = 0; x < acc_lo.size(); ++x) {
            acc_lo[x] += double(run_lo[x]);
            acc_hi[x] += double(run_hi[x]);
            run_lo[x] = run_hi[x] = 0.0f;
        }
    }
};

// Any kernel: the slab's envelope is the min/max over the rows its taps read, a column reads the
// min/max over the columns its taps read (two sparse-table entries, precomputed per view and
// column), widened by the kernel's negative lobes.
struct TapsHull {
    static constexpr std::size_t kSlabs = 8;
    static constexpr std::uint32_t kNone = 0xffffffffu;
    struct Query {
        std::uint32_t a, b;  // sparse-table entries (level offset included); kNone: misses the detector
    };
    const Footprints& t;
    double lobe;
    double margin_factor;  // of max|Q|: the lobes widen by up to 2 |N| (M - m) <= 2 |N| 2 max|Q| / 2
    std::vector<Query> queries;  // [view][iy][ix]

    explicit TapsHull(const Footprints& tables)
        : t(tables), lobe(detail::lobe_factor(tables.interp, 2)), margin_factor(1.0 + 2.0 * lobe) {
        const std::size_t n = t.cells.n, P = t.P;
        queries.resize(t.views * n * n);
        tbb::parallel_for(std::size_t(0), t.views, [&](std::size_t i) {
            const AffineView<double> a(t.field.matrices()[i]);
            for (std::size_t iy = 0; iy < n; ++iy)
                for (std::size_t ix = 0; ix < n; ++ix) {
                    const auto& w = t.cells.widen;
                    const double blo[3] = {t.edge(0, ix) - w[0], t.edge(1, iy) - w[1], 0.0};
                    const double bhi[3] = {t.edge(0, ix + 1) + w[0], t.edge(1, iy + 1) + w[1], 0.0};
                    const DetectorRect r = project_range(a, blo, bhi);
                    const double ulo = std::max(r.u_lo - kPixelWiden, 0.0);
                    const double uhi = std::min(r.u_hi + kPixelWiden, t.cols);
                    Query& q = queries[(i * n + iy) * n + ix];
                    if (ulo > uhi) {
                        q = {kNone, kNone};
                        continue;
                    }
                    long c0, c1;
                    tap_range(ulo - 0.5 + t.au, uhi - 0.5 + t.au, t.interp, t.max_base_u, c0, c1);
                    const std::size_t len = std::size_t(c1 - c0 + 1);
                    std::size_t l = 0;
                    while ((std::size_t(2) << l) <= len) ++l;
                    q = {std::uint32_t(l * P + std::size_t(c0)),
                         std::uint32_t(l * P + std::size_t(c1) + 1 - (std::size_t(1) << l))};
                }
        });
    }

    // Column-wise min/max over the slab's tap rows into emin, emax.
    void reduce_rows(const ViewTable& tab, double vlo, double vhi, float* emin, float* emax) const {
        long r0, r1;
        tap_range(vlo - 0.5 + t.av, vhi - 0.5 + t.av, t.interp, t.max_base_v, r0, r1);
        const std::size_t P = t.P;
        std::copy_n(tab.q + std::size_t(r0) * P, P, emin);
        std::copy_n(tab.q + std::size_t(r0) * P, P, emax);
        for (long r = r0 + 1; r <= r1; ++r) {
            const float* row = tab.q + std::size_t(r) * P;
            for (std::size_t c = 0; c < P; ++c) {
                emin[c] = std::min(emin[c], row[c]);
                emax[c] = std::max(emax[c], row[c]);
            }
        }
    }

    template <std::size_t G>
    void columns(std::size_t i, const AffineView<double>&, double w, SlabGroup<G>& s) const {
        // Locals: the accumulators are doubles, so the compiler would reload any double member
        // (lobe) after every store instead of keeping it in a register.
        const std::size_t nn = t.cells.n * t.cells.n;
        const double lobe_k = lobe;
        const Query* q = queries.data() + i * nn;
        for (std::size_t k = 0; k < nn; ++k) {
            if (s.empty[k]) continue;  // an earlier view missed it: its leaves are empty
            if (q[k].a == kNone) {
                s.empty[k] = 1;
                continue;
            }
            const float* ma = s.tmin.data() + std::size_t(q[k].a) * G;
            const float* mb = s.tmin.data() + std::size_t(q[k].b) * G;
            const float* Ma = s.tmax.data() + std::size_t(q[k].a) * G;
            const float* Mb = s.tmax.data() + std::size_t(q[k].b) * G;
            float* __restrict al = s.run_lo.data() + k * G;
            float* __restrict ah = s.run_hi.data() + k * G;
            for (std::size_t g = 0; g < G; ++g) {
                const double mn = std::min(ma[g], mb[g]);
                const double mx = std::max(Ma[g], Mb[g]);
                al[g] = float(double(al[g]) + w * (mn - lobe_k * (mx - mn)));
                ah[g] = float(double(ah[g]) + w * (mx + lobe_k * (mx - mn)));
            }
        }
    }
};

// One column's bilinear bound for G slabs: the lerps at the footprint's ends and the inner
// columns' sparse-table entries, accumulated with weight w. A function of its own so the two sums
// are restrict: GCC then keeps them in one loop (as locals it could see were distinct allocations
// they were; through the SlabGroup it split them into two, 50 % more instructions).
template <std::size_t G>
inline void add_bilinear_column(const float* __restrict a0, const float* __restrict b0, const float* __restrict A0,
                                const float* __restrict B0, const float* __restrict ima, const float* __restrict imb,
                                const float* __restrict iMa, const float* __restrict iMb, float f_lo, float f_hi,
                                float w, float* __restrict al, float* __restrict ah) {
    for (std::size_t g = 0; g < G; ++g) {
        float mn = std::min(a0[g] + f_lo * (a0[G + g] - a0[g]), b0[g] + f_hi * (b0[G + g] - b0[g]));
        float mx = std::max(A0[g] + f_lo * (A0[G + g] - A0[g]), B0[g] + f_hi * (B0[G + g] - B0[g]));
        mn = std::min(mn, std::min(ima[g], imb[g]));
        mx = std::max(mx, std::max(iMa[g], iMb[g]));
        al[g] += w * mn;
        ah[g] += w * mx;
    }
}

// Exact per-view footprint ranges for bilinear interpolation. Over the footprint rectangle
// [u_lo, u_hi] x [v_lo, v_hi] of a cell, q(u, v) is piecewise bilinear; for fixed u it is
// piecewise linear in v, so its minimum over [v_lo, v_hi] is attained at v_lo, v_hi or a row centre
// in between: q(u, v) >= min_j q(u, v_j) over those "virtual rows" v_j. Each q(., v_j) is the
// u-interpolation of the row R_j (table rows interpolated in v at v_j), and
//   min_j ((1 - f) R_j[k] + f R_j[k+1]) >= (1 - f) E[k] + f E[k+1],  E[c] = min_j R_j[c],
// the linear interpolant L of the envelope E, whose minimum over [u_lo, u_hi] is attained at u_lo,
// u_hi or a column in between. So min over the rectangle >= min(L(u_lo), L(u_hi), min E over the
// columns strictly inside), symmetrically for the maximum: a bound that excludes the table entries
// only the kernel's outer taps would add (the taps hull is ~1 pixel wider per axis, which for
// 1-pixel leaves more than doubles the bound's width). The float lerps err by < 2 ulps of max|Q|:
// within the relative margin.
struct BilinearEnvelope {
    static constexpr std::size_t kSlabs = 32;
    static constexpr double margin_factor = 1.0;
    const Footprints& t;

    // The envelope of the virtual rows at v_lo, v_hi (interpolated) and the row centres between.
    void reduce_rows(const ViewTable& tab, double vlo, double vhi, float* emin, float* emax) const {
        const std::size_t P = t.P, R = t.R;
        const double s_lo = std::clamp(vlo - 0.5 + t.av, 0.0, double(R - 1)),
                     s_hi = std::clamp(vhi - 0.5 + t.av, 0.0, double(R - 1));
        auto virtual_row = [&](double sv, bool first) {
            const std::size_t r = std::min(std::size_t(std::floor(sv)), R - 2);
            const float f = float(sv - double(r));
            const float* a = tab.q + r * P;
            const float* b = a + P;
            for (std::size_t c = 0; c < P; ++c) {
                const float x = a[c] + f * (b[c] - a[c]);
                emin[c] = first ? x : std::min(emin[c], x);
                emax[c] = first ? x : std::max(emax[c], x);
            }
        };
        virtual_row(s_lo, true);
        virtual_row(s_hi, false);
        for (std::size_t r = std::size_t(std::floor(s_lo)) + 1; double(r) < s_hi; ++r) {
            const float* a = tab.q + r * P;
            for (std::size_t c = 0; c < P; ++c) {
                emin[c] = std::min(emin[c], a[c]);
                emax[c] = std::max(emax[c], a[c]);
            }
        }
    }

    // Columns: u over the cell's (widened) x-y rectangle (u does not depend on z). Not distributed:
    // GCC's loop distribution would split this loop into a lo and a hi loop, each recomputing the
    // footprint (18 % more instructions in the whole octree build than one loop).
    template <std::size_t G>
    [[gnu::optimize("no-tree-loop-distribution")]] void columns(std::size_t, const AffineView<double>& a, double w, SlabGroup<G>& s) const {
        // Locals (see TapsHull::columns): nothing double is read through a reference in the loops.
        const std::size_t n = t.cells.n, P = t.P;
        const double wd0 = t.cells.widen[0], wd1 = t.cells.widen[1], au = t.au, cols = t.cols;
        const double lo0 = t.cells.box.lo[0], lo1 = t.cells.box.lo[1], h0 = t.cells.h[0], h1 = t.cells.h[1];
        auto edge0 = [&](std::size_t e) { return lo0 + double(e) * h0; };
        auto edge1 = [&](std::size_t e) { return lo1 + double(e) * h1; };
        const double m0 = a.u_x, m1 = a.u_y, m3 = a.u_c;
        for (std::size_t iy = 0; iy < n; ++iy) {
            const double y0 = edge1(iy) - wd1, y1 = edge1(iy + 1) + wd1;
            const double uy_lo = m3 + std::min(m1 * y0, m1 * y1), uy_hi = m3 + std::max(m1 * y0, m1 * y1);
            for (std::size_t ix = 0; ix < n; ++ix) {
                const std::size_t k = iy * n + ix;
                if (s.empty[k]) continue;  // an earlier view missed it: its leaves are empty
                const double x0 = edge0(ix) - wd0, x1 = edge0(ix + 1) + wd0;
                const double ulo = std::max(uy_lo + std::min(m0 * x0, m0 * x1) - kPixelWiden, 0.0);
                const double uhi = std::min(uy_hi + std::max(m0 * x0, m0 * x1) + kPixelWiden, cols);
                if (ulo > uhi) {
                    s.empty[k] = 1;
                    continue;
                }
                const double su_lo = ulo - 0.5 + au, su_hi = uhi - 0.5 + au;
                const std::size_t k_lo = std::min(std::size_t(std::floor(su_lo)), P - 2);
                const std::size_t k_hi = std::min(std::size_t(std::floor(su_hi)), P - 2);
                const float f_lo = float(su_lo - double(k_lo)), f_hi = float(su_hi - double(k_hi));
                const bool inner = k_hi > k_lo;  // columns k_lo + 1 .. k_hi lie inside
                std::size_t ia = 0, ib = 0;
                if (inner) {
                    const std::size_t len = k_hi - k_lo;
                    const std::size_t l = std::size_t(std::bit_width(len)) - 1;
                    ia = (l * P + k_lo + 1) * G;
                    ib = (l * P + k_hi + 1 - (std::size_t(1) << l)) * G;
                }
                // Without inner columns the interior reads hit the sentinel (+inf / -inf).
                add_bilinear_column<G>(s.tmin.data() + k_lo * G, s.tmin.data() + k_hi * G, s.tmax.data() + k_lo * G,
                                       s.tmax.data() + k_hi * G, s.tmin.data() + (inner ? ia : s.sentinel),
                                       s.tmin.data() + (inner ? ib : s.sentinel), s.tmax.data() + (inner ? ia : s.sentinel),
                                       s.tmax.data() + (inner ? ib : s.sentinel), f_lo, f_hi, float(w),
                                       s.run_lo.data() + k * G, s.run_hi.data() + k * G);
            }
        }
    }
};

// The slab accumulator (parallel beam): per group of G z-slabs, per view, (1) each slab's rows
// reduced into its envelope, level 0 of the sparse table, (2) the sparse levels for all G slabs at
// once (padding and empty slabs carry junk that no result reads), (3) every column's footprint
// accumulated into the G slabs (one vector op); then the leaves, widened by the rounding margin
// (kSumMargin of sum_i w_i max|Q_i| over the slab, an upper bound of the magnitude the sampler's
// float sums err on); empty slabs or columns get the empty range [+inf, -inf].
// Where the leaves' view-stage bounds go (Field::range_over_cells_staged; none: codes null).
struct StageRest {
    std::int16_t* codes = nullptr;
    float scale = 1.0f;  // one for every leaf: fits sum_i w_i max|Q_i| over all views
    std::vector<std::size_t> ends;
};

// The views are summed from the last to the first, so that with stage codes, when the views
// summed so far are exactly those after a stage's end, the sums are that stage's rest bounds
// (widened by the margin of the views summed): no copies of the sums are kept. Float runs end at
// every stage's end as well as after kFloatRun views.
template <class Kernel>
void accumulate_slabs(const Footprints& t, const Kernel& kernel, float* lo, float* hi, const StageRest& stages = {}) {
    constexpr std::size_t G = Kernel::kSlabs;
    const std::size_t n = t.cells.n, P = t.P, levels = t.levels;
    const std::size_t groups = (n + G - 1) / G;
    const std::vector<std::size_t>& ends = stages.ends;
    std::int16_t* const rest = stages.codes;
    const std::size_t T = rest ? ends.size() : 0;
    tbb::parallel_for(std::size_t(0), groups, [&](std::size_t grp) {
        const std::size_t nn = n * n, z0 = grp * G, g_count = std::min(G, n - z0);
        SlabGroup<G> s(nn, levels, P);
        // Writes stage j's codes of the group's leaves from the sums so far (a column or slab some
        // view has missed so far gets no bound: its points are outside the domain anyway).
        // The codes' bricks are the slab groups (stage_code_index): read and written in order.
        auto write_codes = [&](std::size_t j) {
            if constexpr (G != kStageBrick) {
                throw_error<InvalidArgument>("accumulate_slabs: view-stage codes need slab groups of ", kStageBrick,
                                             " layers; this kernel's are ", G);
            }
            double mg[G];
            for (std::size_t g = 0; g < G; ++g)
                mg[g] = s.slab_empty[g] ? kInf : (kSumMargin + kRunMargin) * s.margin[g] + 1e-30;
            const float scale = stages.scale;
            std::int16_t* c = rest + 2 * (j * stage_plane_size(n) + stage_code_index(n, 0, 0, z0));
            for (std::size_t k = 0; k < nn; ++k, c += 2 * G) {
                const double* al = &s.acc_lo[k * G];
                const double* ah = &s.acc_hi[k * G];
                const double none = s.empty[k] ? kInf : 0.0;  // an infinite margin codes "no bound"
                for (std::size_t g = 0; g < g_count; ++g) {
                    c[2 * g] = StageRestCode::lo(al[g] - (mg[g] + none), scale);
                    c[2 * g + 1] = StageRestCode::hi(ah[g] + (mg[g] + none), scale);
                }
            }
        };
        std::size_t stage = T, run = 0;  // the next stage to meet, counted down
        for (std::size_t g = g_count; g < G; ++g) s.slab_empty[g] = true;  // padding
        for (std::size_t r = 0; r < t.views; ++r) {
            const std::size_t i = t.views - 1 - r;  // the last view first (see above)
            const AffineView<double> a(t.field.matrices()[i]);
            const double w = t.field.weights()[i];
            const ViewTable tab = t.field.view_table(i, false);
            for (std::size_t g = 0; g < g_count; ++g) {
                if (s.slab_empty[g]) continue;
                double vlo, vhi;
                if (!slab_rows(a, t.edge(2, z0 + g) - t.cells.widen[2], t.edge(2, z0 + g + 1) + t.cells.widen[2],
                               t.rows, vlo, vhi)) {
                    s.slab_empty[g] = true;
                    continue;
                }
                kernel.reduce_rows(tab, vlo, vhi, s.emin.data(), s.emax.data());
                float big = 0.0f;
                for (std::size_t c = 0; c < P; ++c) {
                    big = std::max(big, std::max(std::abs(s.emin[c]), std::abs(s.emax[c])));
                    s.tmin[c * G + g] = s.emin[c];
                    s.tmax[c * G + g] = s.emax[c];
                }
                s.margin[g] += w * kernel.margin_factor * double(big);
            }
            for (std::size_t l = 1, span = 1; l < levels; ++l, span *= 2) {
                const float* pm = s.tmin.data() + (l - 1) * P * G;
                const float* pM = s.tmax.data() + (l - 1) * P * G;
                float* qm = s.tmin.data() + l * P * G;
                float* qM = s.tmax.data() + l * P * G;
                const std::size_t count = (P + 1 - 2 * span) * G, shift = span * G;
                for (std::size_t x = 0; x < count; ++x) {
                    qm[x] = std::min(pm[x], pm[x + shift]);
                    qM[x] = std::max(pM[x], pM[x + shift]);
                }
            }
            kernel.columns(i, a, w, s);
            const bool stage_end = stage > 0 && i == ends[stage - 1];  // views [ends[stage - 1], K) summed
            if (++run == kFloatRun || stage_end || i == 0) s.flush(), run = 0;
            if (stage_end) write_codes(--stage);
        }
        for (std::size_t g = 0; g < g_count; ++g)
            for (std::size_t k = 0; k < nn; ++k) {
                const std::size_t leaf = (z0 + g) * nn + k;
                if (s.slab_empty[g] || s.empty[k]) {
                    lo[leaf] = kInf;
                    hi[leaf] = -kInf;
                    continue;
                }
                const double mg = (kSumMargin + kRunMargin) * s.margin[g] + 1e-30;
                lo[leaf] = round_down(s.acc_lo[k * G + g] - mg);
                hi[leaf] = round_up(s.acc_hi[k * G + g] + mg);
            }
    });
}

// sum_i w_i max|Q_i| over the stored tables (the values the sampler reads; the per-view maxima
// in parallel, summed in view order): the magnitude that rounding margins and the stage codes'
// scale are relative to.
double table_magnitude(const ProjectionField& f) {
    std::vector<double> max_abs(f.views(), 0.0);
    tbb::parallel_for(std::size_t(0), f.views(), [&](std::size_t i) {
        const ViewTable tab = f.view_table(i, false);
        float m = 0.0f;
        for (std::size_t x = 0; x < tab.rows_padded * tab.pitch; ++x) m = std::max(m, std::abs(tab.q[x]));
        max_abs[i] = double(m);
    });
    double magnitude = 0.0;
    for (std::size_t i = 0; i < f.views(); ++i) magnitude += f.weights()[i] * max_abs[i];
    return magnitude;
}

// First-order tightening of the bilinear slab bounds (parallel beam). The footprint bound above is
// a sum over views of each view's own range, so it cannot see the cancellation between views:
// on Marschner-Lobb its leaves are ~5x wider than f's true range. Around the leaf's centre c,
// with q_i the bilinear interpolant of view i and (du_i, dv) = (u_i(x) - u_i(c), v(x) - v(c)):
//   q_i(c + d) - q_i(c) = int_0^1 grad q_i(c + t d) . d dt,
// and on the footprint rectangle (convex, so it holds the segment) dq_i/du lies in [a_i, A_i], the
// range of the u-differences Q[r][k+1] - Q[r][k] over the texel intervals and rows it touches (in a
// texel cell dq/du is a lerp of two such differences), dq_i/dv in [b_i, B_i] alike. With the
// midpoints m_i, n_i and half-ranges p_i, s_i:
//   f(x) = f(c) + g . (x - c) + r,  g = sum_i w_i (m_i du_i/dx, m_i du_i/dy, n_i dv/dz),
//   |r| <= sum_i w_i (p_i eta_i + s_i h_v),  eta_i, h_v the footprint's half-widths (texels),
// so f over the leaf lies in f(c) +- (|g| . H + R), H the leaf's widened half-size. g keeps the
// views' cancellation (it is the gradient of a smooth field), but R is a sum of per-view slope
// ranges, which the ramp filter's texel-scale ripple keeps large: on render_bench's scene
// |g| . H = 0.032 and R = 0.11 against the footprint bound's width 0.32, so leaves come out 16 %
// narrower on average (iso samples -19 %, DVR -10 %, MIP -21 %) for 4-5x the footprint bound's
// cost. Hence an upgrade of a tree many renders reuse (tighten_cells, RenderContext), not the
// first build. The leaf keeps the intersection with the footprint bound. Applied only where every view's footprint
// lies inside its table (no clamped taps) and spans at most kMaxSpan texel intervals. Rounding:
// the float table differences and lerps err by a few ulps of max|Q_i| per texel of footprint,
// covered by kSumMargin + kRunMargin + 2^-21 (1 + eta + h_v) of sum_i w_i max|Q_i|.
struct FirstOrderBilinear {
    static constexpr std::size_t kSlabs = 16;
    static constexpr double kMaxSpan = 4.0;  // texels: wider footprints do not pay (R grows as width^2)
    // A slab group's per-view arrays (views x P x kSlabs x 5 floats) are held for all views; sets
    // that would need more per thread are not tightened (K = 128 views: up to ~1170 columns).
    static constexpr double kMaxGroupBytes = 48.0 * 1024 * 1024;
    const Footprints& t;

    // Whether the lattice's leaves are small enough for every view, and the arrays fit.
    bool applies() const {
        if (double(t.views) * double(t.P) * double(kSlabs) * 5.0 * sizeof(float) > kMaxGroupBytes) return false;
        for (std::size_t i = 0; i < t.views; ++i) {
            const AffineView<double> a(t.field.matrices()[i]);
            if (eta(a) > kMaxSpan || hv(a) > kMaxSpan) return false;
        }
        return t.cells.n >= 2;
    }
    double half(int ax) const { return 0.5 * t.cells.h[std::size_t(ax)] + t.cells.widen[std::size_t(ax)]; }
    double eta(const AffineView<double>& a) const {
        return std::abs(a.u_x) * half(0) + std::abs(a.u_y) * half(1) + kPixelWiden;
    }
    double hv(const AffineView<double>& a) const { return std::abs(a.v_z) * half(2) + kPixelWiden; }

    // Per group of G z-slabs: (1) every view's per-slab rows reduced to five 1-D arrays over the
    // table's columns (the centre row's values, the u- and v-difference envelopes), kept for all
    // views (views x P x G x 5 floats: a few MB, L3); (2) per lattice row of columns, the five sums
    // over views (n x G x 5 doubles, L2) and the leaves. (Accumulating every column of the group
    // view by view instead streams 10 MB of sums per view through memory: 8x slower. G = 8 / 16 /
    // 32: 0.81 / 0.59 / 0.50 s on render_bench's octree; 16 keeps the arrays at 5.6 MB there.)
    void tighten(float* lo, float* hi, const ProgressCallback& progress) const {
        constexpr std::size_t G = kSlabs;
        const std::size_t n = t.cells.n, nn = n * n, P = t.P, R = t.R, V = t.views;
        const std::size_t groups = (n + G - 1) / G;
        const double mag = table_magnitude(t.field);
        double span_max = 0.0;
        for (std::size_t i = 0; i < V; ++i) {
            const AffineView<double> a(t.field.matrices()[i]);
            span_max = std::max(span_max, eta(a) + hv(a));
        }
        const double mg = (kSumMargin + kRunMargin + 0x1p-21 * (1.0 + span_max)) * mag + 1e-30;
        const double H[3] = {half(0), half(1), half(2)};
        enum { kQ, kUlo, kUhi, kVlo, kVhi, kArrays };
        // Groups in rounds of one per thread (each holds its arrays, kMaxGroupBytes at most),
        // progress and cancellation between rounds on this thread (a leaf is written only once its
        // group is done, so a cancelled call leaves every leaf conservative).
        const std::size_t round = std::size_t(std::max(1, tbb::this_task_arena::max_concurrency()));
        for (std::size_t g0 = 0; g0 < groups; g0 += round) {
        tbb::parallel_for(g0, std::min(groups, g0 + round), [&](std::size_t grp) {
            const std::size_t z0 = grp * G, g_count = std::min(G, n - z0);
            bool slab_skip[G] = {};
            for (std::size_t g = g_count; g < G; ++g) slab_skip[g] = true;  // padding
            // (1) env[((i * kArrays + array) * P + c) * G + g]
            std::vector<float> env(V * kArrays * P * G, 0.0f);
            for (std::size_t i = 0; i < V; ++i) {
                const AffineView<double> a(t.field.matrices()[i]);
                const ViewTable tab = t.field.view_table(i, false);
                const double hvv = hv(a);
                float* e = env.data() + i * kArrays * P * G;
                for (std::size_t g = 0; g < g_count; ++g) {
                    if (slab_skip[g]) continue;
                    const double zc = t.edge(2, z0 + g) + 0.5 * t.cells.h[2];
                    const double tc = a.v_z_only(zc) - 0.5 + t.av, t_lo = tc - hvv, t_hi = tc + hvv;
                    if (!(t_lo >= 0.0 && t_hi <= double(R - 1))) {  // taps clamped at the table's ends
                        slab_skip[g] = true;
                        continue;
                    }
                    const std::size_t r_lo = std::min(std::size_t(t_lo), R - 2), r_hi = std::min(std::size_t(t_hi), R - 2);
                    const std::size_t rc = std::min(std::size_t(tc), R - 2);
                    const float fr = float(tc - double(rc));
                    const float* a0 = tab.q + rc * P;
                    for (std::size_t c = 0; c < P; ++c) {
                        e[(kQ * P + c) * G + g] = a0[c] + fr * (a0[c + P] - a0[c]);
                        float ul = kInf, uh = -kInf, vl = kInf, vh = -kInf;
                        for (std::size_t r = r_lo; r <= r_hi + 1; ++r) {
                            const float* row = tab.q + r * P;
                            if (c + 1 < P) {
                                const float d = row[c + 1] - row[c];
                                ul = std::min(ul, d);
                                uh = std::max(uh, d);
                            }
                            if (r <= r_hi) {
                                const float d = row[c + P] - row[c];
                                vl = std::min(vl, d);
                                vh = std::max(vh, d);
                            }
                        }
                        e[(kUlo * P + c) * G + g] = ul;
                        e[(kUhi * P + c) * G + g] = uh;
                        e[(kVlo * P + c) * G + g] = vl;
                        e[(kVhi * P + c) * G + g] = vh;
                    }
                }
            }
            bool any_slab = false;
            for (std::size_t g = 0; g < g_count; ++g) any_slab = any_slab || !slab_skip[g];
            if (!any_slab) return;
            // (2) per lattice row iy: sums[(array * n + ix) * G + g]
            std::vector<double> F(n * G), Gx(n * G), Gy(n * G), Gz(n * G), Rr(n * G);
            std::vector<unsigned char> skip(n);
            for (std::size_t iy = 0; iy < n; ++iy) {
                bool any = false;
                for (std::size_t ix = 0; ix < n; ++ix) {  // columns whose leaves are all empty need nothing
                    bool col = false;
                    for (std::size_t g = 0; g < g_count; ++g) {
                        const std::size_t leaf = (z0 + g) * nn + iy * n + ix;
                        col = col || lo[leaf] <= hi[leaf];
                    }
                    skip[ix] = col ? 0 : 1;
                    any = any || col;
                }
                if (!any) continue;
                std::fill(F.begin(), F.end(), 0.0);
                std::fill(Gx.begin(), Gx.end(), 0.0);
                std::fill(Gy.begin(), Gy.end(), 0.0);
                std::fill(Gz.begin(), Gz.end(), 0.0);
                std::fill(Rr.begin(), Rr.end(), 0.0);
                const double yc = t.edge(1, iy) + 0.5 * t.cells.h[1];
                for (std::size_t i = 0; i < V; ++i) {
                    const AffineView<double> a(t.field.matrices()[i]);
                    const double w = t.field.weights()[i], et = eta(a);
                    const double gu_x = 0.5 * w * a.u_x, gu_y = 0.5 * w * a.u_y, gv_z = 0.5 * w * a.v_z;
                    const double wr_u = 0.5 * w * et, wr_v = 0.5 * w * hv(a);
                    const float* e = env.data() + i * kArrays * P * G;
                    const float *eq = e + kQ * P * G, *eul = e + kUlo * P * G, *euh = e + kUhi * P * G,
                                *evl = e + kVlo * P * G, *evh = e + kVhi * P * G;
                    for (std::size_t ix = 0; ix < n; ++ix) {
                        if (skip[ix]) continue;
                        const double xc = t.edge(0, ix) + 0.5 * t.cells.h[0];
                        const double sc = a.u_xy(xc, yc) - 0.5 + t.au, s_lo = sc - et, s_hi = sc + et;
                        if (!(s_lo >= 0.0 && s_hi <= double(P - 1))) {
                            skip[ix] = 1;
                            continue;
                        }
                        const std::size_t k_lo = std::min(std::size_t(s_lo), P - 2), k_hi = std::min(std::size_t(s_hi), P - 2);
                        const std::size_t kc = std::min(std::size_t(sc), P - 2);
                        const float fc = float(sc - double(kc));
                        float ul[G], uh[G], vl[G], vh[G];
                        for (std::size_t g = 0; g < G; ++g) {
                            ul[g] = eul[k_lo * G + g];
                            uh[g] = euh[k_lo * G + g];
                            vl[g] = std::min(evl[k_lo * G + g], evl[(k_hi + 1) * G + g]);
                            vh[g] = std::max(evh[k_lo * G + g], evh[(k_hi + 1) * G + g]);
                        }
                        for (std::size_t c = k_lo + 1; c <= k_hi; ++c)
                            for (std::size_t g = 0; g < G; ++g) {
                                ul[g] = std::min(ul[g], eul[c * G + g]);
                                uh[g] = std::max(uh[g], euh[c * G + g]);
                                vl[g] = std::min(vl[g], evl[c * G + g]);
                                vh[g] = std::max(vh[g], evh[c * G + g]);
                            }
                        const float* q0 = eq + kc * G;
                        double* __restrict f = F.data() + ix * G;
                        double* __restrict gx = Gx.data() + ix * G;
                        double* __restrict gy = Gy.data() + ix * G;
                        double* __restrict gz = Gz.data() + ix * G;
                        double* __restrict rr = Rr.data() + ix * G;
                        for (std::size_t g = 0; g < G; ++g) {
                            const double su = double(ul[g]) + double(uh[g]), sv = double(vl[g]) + double(vh[g]);
                            f[g] += w * double(q0[g] + fc * (q0[G + g] - q0[g]));
                            gx[g] += gu_x * su;
                            gy[g] += gu_y * su;
                            gz[g] += gv_z * sv;
                            rr[g] += wr_u * (double(uh[g]) - double(ul[g])) + wr_v * (double(vh[g]) - double(vl[g]));
                        }
                    }
                }
                for (std::size_t g = 0; g < g_count; ++g) {
                    if (slab_skip[g]) continue;
                    for (std::size_t ix = 0; ix < n; ++ix) {
                        const std::size_t leaf = (z0 + g) * nn + iy * n + ix, x = ix * G + g;
                        if (skip[ix] || !(lo[leaf] <= hi[leaf])) continue;
                        const double half_width =
                            std::abs(Gx[x]) * H[0] + std::abs(Gy[x]) * H[1] + std::abs(Gz[x]) * H[2] + Rr[x] + mg;
                        const float tl = round_down(F[x] - half_width), th = round_up(F[x] + half_width);
                        // Two bounds of one set of values are disjoint only if the leaf has no value
                        // at all: keep the footprint bound then rather than call it empty on rounding.
                        if (tl > hi[leaf] || th < lo[leaf]) continue;
                        lo[leaf] = std::max(lo[leaf], tl);
                        hi[leaf] = std::min(hi[leaf], th);
                    }
                }
            }
        });
            const double done = double(std::min(groups, g0 + round)) / double(groups);
            if (progress && !progress(done))
                throw_error<Cancelled>("MinMaxOctree.tightened: cancelled after ", std::min(groups, g0 + round), " of ",
                                       groups, " slab groups");
        }
    }
};

// The range of a kernel's interpolant over the detector rectangle [ulo, uhi] x [vlo, vhi]
// (pixels): the hull of the taps it reads (per-row sparse tables), widened by the kernel's lobe.
void taps_rect_range(const Footprints& t, const std::vector<SparseMinMax>& rowsp, double lobe, double ulo,
                     double uhi, double vlo, double vhi, double& l, double& u) {
    long c0, c1, r0, r1;
    tap_range(ulo - 0.5 + t.au, uhi - 0.5 + t.au, t.interp, t.max_base_u, c0, c1);
    tap_range(vlo - 0.5 + t.av, vhi - 0.5 + t.av, t.interp, t.max_base_v, r0, r1);
    float mn = kInf, mx = -kInf;
    for (long row = r0; row <= r1; ++row) {
        float qa, qb;
        rowsp[std::size_t(row)].query(std::size_t(c0), std::size_t(c1), qa, qb);
        mn = std::min(mn, qa);
        mx = std::max(mx, qb);
    }
    l = double(mn) - lobe * (double(mx) - double(mn));
    u = double(mx) + lobe * (double(mx) - double(mn));
}

// General affine views: per view, per-row sparse tables; every cell's footprint rows looped.
void bound_cells_general(const Footprints& t, float* lo, float* hi, const ProgressCallback& progress) {
    const std::size_t n = t.cells.n, cells = n * n * n, P = t.P;
    const double lobe = detail::lobe_factor(t.interp, 2);
    const auto& wd = t.cells.widen;
    std::vector<double> acc_lo(cells, 0.0), acc_hi(cells, 0.0), acc_mag(cells, 0.0);
    std::vector<unsigned char> empty(cells, 0);
    for (std::size_t i = 0; i < t.views; ++i) {
        const AffineView<double> a(t.field.matrices()[i]);
        const double w = t.field.weights()[i];
        const ViewTable tab = t.field.view_table(i, false);
        std::vector<SparseMinMax> rowsp(tab.rows_padded);
        tbb::parallel_for(std::size_t(0), tab.rows_padded, [&](std::size_t r) {
            const float* row = tab.q + r * P;
            rowsp[r].build(row, row, P);
        });
        tbb::parallel_for(std::size_t(0), n, [&](std::size_t iz) {
            for (std::size_t iy = 0; iy < n; ++iy)
                for (std::size_t ix = 0; ix < n; ++ix) {
                    const std::size_t leaf = (iz * n + iy) * n + ix;
                    if (empty[leaf]) continue;
                    const double blo[3] = {t.edge(0, ix) - wd[0], t.edge(1, iy) - wd[1], t.edge(2, iz) - wd[2]};
                    const double bhi[3] = {t.edge(0, ix + 1) + wd[0], t.edge(1, iy + 1) + wd[1],
                                           t.edge(2, iz + 1) + wd[2]};
                    const DetectorRect r = project_range(a, blo, bhi);
                    const double ulo = std::max(r.u_lo - kPixelWiden, 0.0);
                    const double uhi = std::min(r.u_hi + kPixelWiden, t.cols);
                    const double vlo = std::max(r.v_lo - kPixelWiden, 0.0);
                    const double vhi = std::min(r.v_hi + kPixelWiden, t.rows);
                    if (ulo > uhi || vlo > vhi) {
                        empty[leaf] = 1;
                        continue;
                    }
                    double l, u;
                    taps_rect_range(t, rowsp, lobe, ulo, uhi, vlo, vhi, l, u);
                    acc_lo[leaf] += w * l;
                    acc_hi[leaf] += w * u;
                    acc_mag[leaf] += w * std::max(std::abs(l), std::abs(u));
                }
        });
        if (progress && !progress(0.95 * double(i + 1) / double(t.views)))
            throw_error<Cancelled>("MinMaxOctree.build: cancelled after view ", i + 1, " of ", t.views);
    }
    tbb::parallel_for(std::size_t(0), cells, [&](std::size_t q) {
        if (empty[q]) {
            lo[q] = kInf;
            hi[q] = -kInf;
            return;
        }
        const double margin = kSumMargin * acc_mag[q] + 1e-30;
        lo[q] = round_down(acc_lo[q] - margin);
        hi[q] = round_up(acc_hi[q] + margin);
    });
}

// The exact range of the bilinear interpolant of a table over the index-space rectangle
// [s_lo, s_hi] (columns) x [t_lo, t_hi] (rows), both inside the table (BilinearEnvelope's
// argument for one rectangle): for u between columns k and k+1 (fraction f) the value is
// (1 - f) C_k(v) + f C_{k+1}(v) with C_c the column's linear interpolant in v, so its minimum over
// v is >= (1 - f) E[k] + f E[k+1], E[c] = min of C_c over [t_lo, t_hi] (at t_lo, t_hi or a row in
// between); and that lerp of E is smallest at s_lo, s_hi or a column in between. Max alike.
void bilinear_rect_range(const float* q, std::size_t P, std::size_t R, double s_lo, double s_hi, double t_lo,
                         double t_hi, double& mn, double& mx) {
    const std::size_t k_lo = std::min(std::size_t(std::floor(s_lo)), P - 2);
    const std::size_t k_hi = std::min(std::size_t(std::floor(s_hi)), P - 2);
    const std::size_t r_lo = std::min(std::size_t(std::floor(t_lo)), R - 2);
    const std::size_t r_hi = std::min(std::size_t(std::floor(t_hi)), R - 2);
    const double g_lo = t_lo - double(r_lo), g_hi = t_hi - double(r_hi);
    double emin[8], emax[8];  // columns k_lo .. k_hi + 1 (a leaf's footprint spans a few pixels)
    const std::size_t nc = std::min<std::size_t>(k_hi + 2 - k_lo, 8);
    for (std::size_t j = 0; j < nc; ++j) {
        const float* col = q + k_lo + j;
        const double a = col[r_lo * P], b = col[(r_lo + 1) * P], c = col[r_hi * P], d = col[(r_hi + 1) * P];
        double lo = a + g_lo * (b - a), hi = lo;
        const double e = c + g_hi * (d - c);
        lo = std::min(lo, e);
        hi = std::max(hi, e);
        for (std::size_t r = r_lo + 1; r <= r_hi; ++r) {
            const double x = col[r * P];
            lo = std::min(lo, x);
            hi = std::max(hi, x);
        }
        emin[j] = lo;
        emax[j] = hi;
    }
    if (nc < k_hi + 2 - k_lo) {  // a footprint wider than 7 pixels: the plain hull of its columns
        mn = kInf;
        mx = -kInf;
        for (std::size_t c = k_lo; c <= k_hi + 1; ++c)
            for (std::size_t r = r_lo; r <= r_hi + 1; ++r) {
                mn = std::min(mn, double(q[r * P + c]));
                mx = std::max(mx, double(q[r * P + c]));
            }
        return;
    }
    const double f_lo = s_lo - double(k_lo), f_hi = s_hi - double(k_hi);
    const std::size_t h = k_hi - k_lo;  // emin[h], emin[h + 1]: the columns about s_hi
    mn = std::min(emin[0] + f_lo * (emin[1] - emin[0]), emin[h] + f_hi * (emin[h + 1] - emin[h]));
    mx = std::max(emax[0] + f_lo * (emax[1] - emax[0]), emax[h] + f_hi * (emax[h + 1] - emax[h]));
    for (std::size_t j = 1; j <= h; ++j) {
        mn = std::min(mn, emin[j]);
        mx = std::max(mx, emax[j]);
    }
}

// Cone beam (projective views): as bound_cells_general, with each cell's footprint the bounds
// of its 8 projected corners (project_range: exact while w > 0 on the cell, which the set's
// coverage check guarantees inside the field's box; a cell not wholly in front of a source is
// left unbounded, [-inf, +inf], never wrongly empty) and the sample's distance weight
// c = 1 / w^2 in [c_lo, c_hi] over the cell: c q with q in [l, u] lies in
// [min(c_lo l, c_hi l), max(c_lo u, c_hi u)] (c > 0). The sampler's float u = uw / w errs by a few
// ulps of |u| (< 1e-3 px for detectors under ~4000 columns: kPixelWiden), its 1 / w^2 by a few
// ulps, within the relative sum margin.
// A circular, untilted cone-beam view factors: u w and w do not depend on z, and v w is
// alpha w + v_z z (the detector's rows are parallel to the axis), so a leaf's footprint is its
// (x, y) column's u range and w range (4 corners, once per column) and v = alpha + v_z z / w at
// the extremes of z and w (no divide per corner). The float matrix makes the factoring exact only
// to rounding: `slack` bounds |v w - (alpha w + v_z z)| over the lattice's box, and v is widened by
// slack / w_lo. Returns false (use the 8 corners) when a row depends on z or the slack exceeds
// 1e-4 px.
struct SeparableCone {
    double alpha = 0, slack = 0;
    bool ok = false;
    SeparableCone(const ProjectiveView<double>& a, const CellLattice& cells, const std::array<double, 3>& widen) {
        if (a.u_z != 0.0 || a.w_z != 0.0 || a.w_c == 0.0) return;
        alpha = a.v_c / a.w_c;
        double mag[3] = {0, 0, 0};
        for (int k = 0; k < 3; ++k)
            mag[k] = std::max(std::abs(cells.edge(k, 0)), std::abs(cells.edge(k, cells.n))) + widen[k];
        slack = std::abs(a.v_x - alpha * a.w_x) * mag[0] + std::abs(a.v_y - alpha * a.w_y) * mag[1] +
                std::abs(a.v_c - alpha * a.w_c);
        // (The products above round too: a relative 1e-12 of the terms covers them.)
        slack += 1e-12 * (std::abs(a.v_x) * mag[0] + std::abs(a.v_y) * mag[1] + std::abs(a.v_c));
        ok = slack <= 1e-4;
    }
};

void bound_cells_projective(const Footprints& t, float* lo, float* hi, const ProgressCallback& progress) {
    const std::size_t n = t.cells.n, cells = n * n * n, P = t.P;
    const double lobe = detail::lobe_factor(t.interp, 2);
    const auto& wd = t.cells.widen;
    std::vector<double> acc_lo(cells, 0.0), acc_hi(cells, 0.0), acc_mag(cells, 0.0);
    std::vector<unsigned char> empty(cells, 0), unbounded(cells, 0);
    for (std::size_t i = 0; i < t.views; ++i) {
        const ProjectiveView<double> a(t.field.matrices()[i]);
        const double w = t.field.weights()[i];
        const ViewTable tab = t.field.view_table(i, false);
        const bool bilinear = t.interp == Interpolation::linear;
        std::vector<SparseMinMax> rowsp(bilinear ? 0 : tab.rows_padded);
        tbb::parallel_for(std::size_t(0), rowsp.size(), [&](std::size_t r) {
            const float* row = tab.q + r * P;
            rowsp[r].build(row, row, P);
        });
        // Circular scans: each (x, y) column's u and w ranges once per view (n^2, not 8 n^3 corners).
        const SeparableCone sep(a, t.cells, wd);
        std::vector<ProjectedBox> columns(sep.ok ? n * n : 0);
        tbb::parallel_for(std::size_t(0), columns.size(), [&](std::size_t c) {
            const std::size_t ix = c % n, iy = c / n;
            const double blo[3] = {t.edge(0, ix) - wd[0], t.edge(1, iy) - wd[1], 0.0};
            const double bhi[3] = {t.edge(0, ix + 1) + wd[0], t.edge(1, iy + 1) + wd[1], 0.0};
            columns[c] = project_range(a, blo, bhi);  // z = 0: u and w do not depend on z
        });
        tbb::parallel_for(std::size_t(0), n, [&](std::size_t iz) {
            for (std::size_t iy = 0; iy < n; ++iy)
                for (std::size_t ix = 0; ix < n; ++ix) {
                    const std::size_t leaf = (iz * n + iy) * n + ix;
                    if (empty[leaf] || unbounded[leaf]) continue;
                    const double blo[3] = {t.edge(0, ix) - wd[0], t.edge(1, iy) - wd[1], t.edge(2, iz) - wd[2]};
                    const double bhi[3] = {t.edge(0, ix + 1) + wd[0], t.edge(1, iy + 1) + wd[1],
                                           t.edge(2, iz + 1) + wd[2]};
                    ProjectedBox b;
                    if (sep.ok) {
                        b = columns[iy * n + ix];
                        if (b.in_front) {
                            // v = alpha + v_z z / w: extremes at z's and w's ends (w > 0 on the column).
                            const double r_lo = 1.0 / b.w_hi, r_hi = 1.0 / b.w_lo;
                            const double z0 = a.v_z * blo[2], z1 = a.v_z * bhi[2];
                            const double c[4] = {z0 * r_lo, z0 * r_hi, z1 * r_lo, z1 * r_hi};
                            const double e = sep.slack * r_hi;
                            b.rect.v_lo = sep.alpha + std::min({c[0], c[1], c[2], c[3]}) - e;
                            b.rect.v_hi = sep.alpha + std::max({c[0], c[1], c[2], c[3]}) + e;
                        }
                    } else {
                        b = project_range(a, blo, bhi);
                    }
                    if (!b.in_front) {
                        unbounded[leaf] = 1;
                        continue;
                    }
                    const DetectorRect& r = b.rect;
                    const double ulo = std::max(r.u_lo - kPixelWiden, 0.0);
                    const double uhi = std::min(r.u_hi + kPixelWiden, t.cols);
                    const double vlo = std::max(r.v_lo - kPixelWiden, 0.0);
                    const double vhi = std::min(r.v_hi + kPixelWiden, t.rows);
                    if (ulo > uhi || vlo > vhi) {
                        empty[leaf] = 1;
                        continue;
                    }
                    double l, u;
                    if (bilinear) {
                        // Exact for the bilinear kernel (the footprint, not its taps' hull); the
                        // sampler's float lerps err by a few ulps of max|Q|, within the margin.
                        bilinear_rect_range(tab.q, P, tab.rows_padded, ulo - 0.5 + t.au, uhi - 0.5 + t.au,
                                            vlo - 0.5 + t.av, vhi - 0.5 + t.av, l, u);
                    } else {
                        taps_rect_range(t, rowsp, lobe, ulo, uhi, vlo, vhi, l, u);
                    }
                    const double c_lo = b.weight_lo(), c_hi = b.weight_hi();
                    acc_lo[leaf] += w * std::min(c_lo * l, c_hi * l);
                    acc_hi[leaf] += w * std::max(c_lo * u, c_hi * u);
                    acc_mag[leaf] += w * c_hi * std::max(std::abs(l), std::abs(u));
                }
        });
        if (progress && !progress(0.95 * double(i + 1) / double(t.views)))
            throw_error<Cancelled>("MinMaxOctree.build: cancelled after view ", i + 1, " of ", t.views);
    }
    tbb::parallel_for(std::size_t(0), cells, [&](std::size_t q) {
        if (empty[q]) {
            lo[q] = kInf;
            hi[q] = -kInf;
            return;
        }
        if (unbounded[q]) {
            lo[q] = -kInf;
            hi[q] = kInf;
            return;
        }
        const double margin = kSumMargin * acc_mag[q] + 1e-30;
        lo[q] = round_down(acc_lo[q] - margin);
        hi[q] = round_up(acc_hi[q] + margin);
    });
}

}  // namespace

void ProjectionField::range_over_cells(const CellLattice& cells, float* lo, float* hi,
                                       const ProgressCallback& progress) const {
    const Footprints t(*this, cells);
    if (m_projective) {
        bound_cells_projective(t, lo, hi, progress);
        return;
    }
    if (!m_separates_z) {
        bound_cells_general(t, lo, hi, progress);
        return;
    }
    const std::size_t n = cells.n;
    if (m_options.interpolation == Interpolation::linear) {
        accumulate_slabs(t, BilinearEnvelope{t}, lo, hi);
    } else {
        check_allocation("MinMaxOctree.build", double(m_views) * double(n * n) * sizeof(TapsHull::Query));
        accumulate_slabs(t, TapsHull(t), lo, hi);
    }
    if (progress && !progress(0.95)) throw_error<Cancelled>("MinMaxOctree.build: cancelled after the leaves");
}

void ProjectionField::range_over_cells_staged(const CellLattice& cells, float* lo, float* hi, std::int16_t* rest,
                                              float* rest_scale, const ProgressCallback& progress) const {
    const std::vector<std::size_t>& ends = view_stages();
    if (ends.empty())
        throw_error<InvalidArgument>("ProjectionField.range_over_cells_staged: field '", name(),
                                     "' has no view stages (parallel beam, linear float32 tables and AVX2 only)");
    // One scale for every code: |a rest bound| <= sum_i w_i max|Q_i| over the stored tables,
    // times 1 + the margins (< 1e-4).
    *rest_scale = StageRestCode::scale_for(table_magnitude(*this) * (1.0 + 1e-3) + 1e-30);
    const Footprints t(*this, cells);
    accumulate_slabs(t, BilinearEnvelope{t}, lo, hi, StageRest{rest, *rest_scale, ends});
    if (progress && !progress(0.95)) throw_error<Cancelled>("MinMaxOctree.build: cancelled after the leaves");
}

bool ProjectionField::tighten_cells(const CellLattice& cells, float* lo, float* hi,
                                    const ProgressCallback& progress) const {
    if (m_projective || m_options.interpolation != Interpolation::linear || !m_separates_z) return false;
    const Footprints t(*this, cells);
    const FirstOrderBilinear first_order{t};
    if (!first_order.applies()) return false;
    first_order.tighten(lo, hi, progress);
    return true;
}

std::array<float, 2> ProjectionField::range_over(const Aabb& box) const {
    return range_over_as_one_cell(box);
}

}  // namespace d2vr
