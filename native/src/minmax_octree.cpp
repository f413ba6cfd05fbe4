// SPDX-License-Identifier: GPL-3.0-or-later
// Min-max octree construction and the front-to-back ray walk.
//
// Why the bounds are conservative. A D2VR value is f(x) = sum_i w_i q_i(x) with q_i(x) the
// interpolated value of view i's table at (u_i(x), v_i(x)). For x in a leaf C, (u_i, v_i) lies in
// the projection of C, i.e. inside the rectangle spanned by the projected corners (u and v are
// affine), and q_i reads only the table entries of the kernel taps of that rectangle. Let m_i, M_i
// be the min and max of those entries. With tap weights a_j b_k (tensor product, sum = 1):
//   - nearest, linear, B-spline (coefficients): a_j b_k >= 0, so q_i in [m_i, M_i] (convex hull).
//     For B-splines the table holds coefficients, not values; the hull of the coefficients still
//     bounds the value since the weights are non-negative and sum to 1.
//   - Catmull-Rom has negative lobes: per axis a_0 = -f(1-f)^2/2 <= 0, a_3 = -f^2(1-f)/2 <= 0,
//     a_1, a_2 >= 0, and sum_j |a_j| = 1 + f(1-f) <= 5/4. In 2-D S = sum |a_j b_k| <= 25/16. Split
//     the weights into positive part P and negative part N (P + N = 1, P - N = S): then
//     q = sum a_j b_k Q_jk >= P m + N M = m - |N| (M - m) with |N| = (S - 1)/2 <= 9/32, and
//     symmetrically q <= M + 9/32 (M - m). (3-D grids: S <= 125/64, |N| <= 61/128.)
// Then f(C) is within [sum_i w_i lo_i, sum_i w_i hi_i] (w_i > 0; the seed's Eq. 4-5). Points
// outside some view's detector are outside the domain (NaN), so the rectangle is first clipped to
// the detector [0, U] x [0, V]; a leaf that some view cannot see at all is empty.
// Rounding: the leaf box is widened by a relative 1e-5 of its size (a float sample point may sit
// a few ulps outside the box it was assigned to), the footprint by 1e-3 pixel, and the sum by a
// relative 1e-5 of sum_i w_i max|Q| (the sampler's float interpolation and 32-view float blocks
// err by < ~2e-6 of that, see projection_field.cpp).
#include <d2vr/error.hpp>
#include <d2vr/grid_field.hpp>
#include <d2vr/minmax_octree.hpp>
#include <d2vr/projection_field.hpp>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <bit>
#include <chrono>
#include <cmath>
#include <cstring>
#include <limits>

namespace d2vr {

namespace {

constexpr float kInf = std::numeric_limits<float>::infinity();
constexpr double kBoxWiden = 1e-5;    // of the leaf size
constexpr double kPixelWiden = 1e-3;  // detector pixels
constexpr double kSumMargin = 1e-5;   // of sum_i w_i max|Q_i|

// Rounds a double bound outwards to float.
float down(double x) {
    float f = float(x);
    if (double(f) > x) f = std::nextafter(f, -kInf);
    return f;
}
float up(double x) {
    float f = float(x);
    if (double(f) < x) f = std::nextafter(f, kInf);
    return f;
}

// Negative-lobe widening factor |N| of a kernel in `dims` dimensions (see the file comment).
double lobe_factor(Interpolation interp, int dims) {
    if (interp != Interpolation::catmull_rom) return 0.0;
    const double s = std::pow(1.25, dims);
    return 0.5 * (s - 1.0);
}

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


// Detector rows [v_lo, v_hi] a parallel-beam view sees for the z-slab [z_lo, z_hi] (v depends on
// z alone), widened against rounding and clipped to the detector; false if the slab misses it.
bool slab_rows(const ViewMatrix& mat, double z_lo, double z_hi, double rows, double& v_lo, double& v_hi) {
    v_lo = double(mat[6]) * z_lo + mat[7];
    v_hi = double(mat[6]) * z_hi + mat[7];
    if (v_lo > v_hi) std::swap(v_lo, v_hi);
    v_lo = std::max(v_lo - kPixelWiden, 0.0);
    v_hi = std::min(v_hi + kPixelWiden, rows);
    return v_lo <= v_hi;
}


// Writes the leaf bounds of G z-slabs from their accumulated per-view sums (interleaved
// [column][slab]), widened by the rounding margin (kSumMargin of sum_i w_i max|Q_i| over the slab,
// an upper bound of the magnitude the sampler's float sums err on); empty slabs or columns get
// the empty range [+inf, -inf].
template <std::size_t G>
void store_slab_leaves(std::size_t z0, std::size_t g_count, std::size_t nn, const bool (&slab_empty)[G],
                       const std::vector<unsigned char>& empty, const std::vector<double>& acc_lo,
                       const std::vector<double>& acc_hi, const double (&margin)[G], std::vector<float>& lo,
                       std::vector<float>& hi) {
    for (std::size_t g = 0; g < g_count; ++g)
        for (std::size_t k = 0; k < nn; ++k) {
            const std::size_t leaf = (z0 + g) * nn + k;
            if (slab_empty[g] || empty[k]) {
                lo[leaf] = kInf;
                hi[leaf] = -kInf;
                continue;
            }
            const double mg = kSumMargin * margin[g] + 1e-30;
            lo[leaf] = down(acc_lo[k * G + g] - mg);
            hi[leaf] = up(acc_hi[k * G + g] + mg);
        }
}

void check_depth(const char* where, int depth) {
    if (depth < 0 || depth > MinMaxOctree::kMaxDepth)
        throw_error<InvalidArgument>(where, ": depth out of range; expected 0..", MinMaxOctree::kMaxDepth,
                                     " (0 = automatic), got ", depth);
}

}  // namespace

// ---------------------------------------------------------------------------------------------

MinMaxOctree::MinMaxOctree(const Aabb& box, int depth, std::vector<float> leaf_lo, std::vector<float> leaf_hi) {
    check_depth("MinMaxOctree", depth);
    const std::size_t n = std::size_t(1) << depth, cells = n * n * n;
    if (leaf_lo.size() != cells || leaf_hi.size() != cells)
        throw_error<ShapeError>("MinMaxOctree: leaf bounds have ", leaf_lo.size(), " and ", leaf_hi.size(),
                                " values; expected (2^depth)^3 = ", cells, " each");
    for (int a = 0; a < 3; ++a)
        if (!(box.hi[a] > box.lo[a]))
            throw_error<GeometryError>("MinMaxOctree: box axis ", a, " is [", box.lo[a], ", ", box.hi[a],
                                       "]; expected lo < hi");
    m_box = box;
    m_depth = depth;
    m_nodes.resize(depth + 1);
    auto& leaves = m_nodes[depth];
    leaves.resize(cells);
    for (std::size_t z = 0; z < n; ++z)
        for (std::size_t y = 0; y < n; ++y)
            for (std::size_t x = 0; x < n; ++x) {
                const std::size_t q = (z * n + y) * n + x;
                leaves[morton(x, y, z)] = Node{leaf_lo[q], leaf_hi[q]};
            }
    propagate();
}

void MinMaxOctree::propagate() {
    for (int level = m_depth - 1; level >= 0; --level) {
        const std::size_t count = std::size_t(1) << (3 * level);
        const auto& child = m_nodes[level + 1];
        auto& parent = m_nodes[level];
        parent.resize(count);
        for (std::size_t p = 0; p < count; ++p) {
            Node nd{kInf, -kInf};
            for (std::size_t c = 0; c < 8; ++c) {
                nd.lo = std::min(nd.lo, child[8 * p + c].lo);
                nd.hi = std::max(nd.hi, child[8 * p + c].hi);
            }
            parent[p] = nd;
        }
    }
}

std::size_t MinMaxOctree::node_count() const {
    std::size_t s = 0;
    for (const auto& l : m_nodes) s += l.size();
    return s;
}

void MinMaxOctree::level_bounds(int level, std::vector<float>& lo, std::vector<float>& hi) const {
    if (level < 0 || level > m_depth)
        throw_error<InvalidArgument>("MinMaxOctree.level_bounds: level out of range; expected 0..", m_depth,
                                     ", got ", level);
    const std::size_t n = std::size_t(1) << level;
    lo.resize(n * n * n);
    hi.resize(n * n * n);
    for (std::size_t z = 0; z < n; ++z)
        for (std::size_t y = 0; y < n; ++y)
            for (std::size_t x = 0; x < n; ++x) {
                const Node& nd = m_nodes[level][morton(x, y, z)];
                lo[(z * n + y) * n + x] = nd.lo;
                hi[(z * n + y) * n + x] = nd.hi;
            }
}

Aabb MinMaxOctree::cell_box(int level, std::size_t ix, std::size_t iy, std::size_t iz) const {
    const double n = double(std::size_t(1) << level);
    const std::size_t idx[3] = {ix, iy, iz};
    Aabb b;
    for (int a = 0; a < 3; ++a) {
        const double h = (m_box.hi[a] - m_box.lo[a]) / n;
        b.lo[a] = m_box.lo[a] + double(idx[a]) * h;
        b.hi[a] = idx[a] + 1 == std::size_t(n) ? m_box.hi[a] : m_box.lo[a] + double(idx[a] + 1) * h;
    }
    return b;
}

bool MinMaxOctree::supports(const Field& field) {
    return dynamic_cast<const ProjectionField*>(&field) || dynamic_cast<const GridField*>(&field);
}

int MinMaxOctree::automatic_depth(const Field& field, double leaf_texels) {
    const double texel = field.sampling_pitch_mm();
    if (!(texel > 0) || !std::isfinite(texel)) return 5;
    if (!(leaf_texels > 0)) leaf_texels = dynamic_cast<const ProjectionField*>(&field) ? 1.0 : 4.0;
    // Leaves about leaf_texels wide along the longest axis; but the octree is complete (2^d leaves
    // along every axis), so along a thin axis (a one-row set is a slab one detector row thick) the
    // leaves would be far thinner than the data's texels, and their number has no relation to the
    // detail the field holds. So the depth is also limited by the box's extent in texel-sized cells:
    // at most 8 leaves per cell (one level finer than a cube of such cells), which leaves near-cubic
    // boxes as they were and a one-row set of 128 columns at depth 5 (37 k nodes, not 2.4 M).
    const auto s = field.bounds().size();
    const double extent = std::max({s[0], s[1], s[2]});
    const double cells = extent / (leaf_texels * texel);
    const int d_extent = int(std::ceil(std::log2(std::max(cells, 2.0)) - 1e-9));
    double log2_cells = 0.0;
    for (int a = 0; a < 3; ++a) log2_cells += std::log2(std::max(1.0, s[a] / (leaf_texels * texel)));
    const int d_cells = 1 + int(std::floor(log2_cells / 3.0 + 1e-9));
    return std::clamp(std::min(d_extent, d_cells), 1, 7);
}

MinMaxOctree::FieldSignature MinMaxOctree::signature(const Field& field) {
    FieldSignature sig;
    sig.name = field.name();
    sig.bounds = field.bounds();
    float p[24];
    for (int k = 0; k < 8; ++k)
        for (int a = 0; a < 3; ++a)
            p[3 * k + a] = static_cast<float>(sig.bounds.lo[a] + (((k >> a) & 1) ? 0.7 : 0.3) *
                                                                     (sig.bounds.hi[a] - sig.bounds.lo[a]));
    field.values(p, 8, sig.probes.data());
    return sig;
}

bool MinMaxOctree::FieldSignature::operator==(const FieldSignature& o) const {
    // Bitwise for the probes: NaN (outside the domain) equals NaN.
    return name == o.name && bounds.lo == o.bounds.lo && bounds.hi == o.bounds.hi &&
           std::memcmp(probes.data(), o.probes.data(), sizeof(float) * probes.size()) == 0;
}

bool MinMaxOctree::built_for(const Field& field) const {
    return m_signature.name.empty() || m_signature == signature(field);
}

MinMaxOctree MinMaxOctree::build(const Field& field, int depth, const ProgressCallback& progress) {
    if (const auto* pf = dynamic_cast<const ProjectionField*>(&field)) return build(*pf, depth, progress);
    if (const auto* gf = dynamic_cast<const GridField*>(&field)) return build(*gf, depth, progress);
    throw_error<InvalidArgument>("MinMaxOctree.build: field '", field.name(),
                                 "' has no min-max bounds; expected a ProjectionField or GridField (analytic "
                                 "fields render without culling)");
}

// Exact per-view footprint ranges for bilinear interpolation (parallel beam). Over the footprint
// rectangle [u_lo, u_hi] x [v_lo, v_hi] of a leaf, q(u, v) is piecewise bilinear; for fixed u it is
// piecewise linear in v, so its minimum over [v_lo, v_hi] is attained at v_lo, v_hi or a row centre
// in between: q(u, v) >= min_j q(u, v_j) over those "virtual rows" v_j. Each q(., v_j) is the
// u-interpolation of the row R_j (table rows interpolated in v at v_j), and
//   min_j ((1 - f) R_j[k] + f R_j[k+1]) >= (1 - f) E[k] + f E[k+1],  E[c] = min_j R_j[c],
// the linear interpolant L of the envelope E, whose minimum over [u_lo, u_hi] is attained at u_lo,
// u_hi or a column in between. So min over the rectangle >= min(L(u_lo), L(u_hi), min E over the
// columns strictly inside), symmetrically for the maximum: a bound that excludes the table entries
// only the kernel's outer taps would add (the taps hull is ~1 pixel wider per axis, which for
// 1-pixel leaves more than doubles the bound's width). E per slab depends on z only, the columns
// on (x, y) only, so slabs share their column work as in the taps path.
void MinMaxOctree::build_bilinear_parallel_beam(const ProjectionField& field, std::size_t n, const double* h,
                                                const double* widen, std::vector<float>& lo, std::vector<float>& hi) {
    const Aabb box = field.bounds();
    const std::size_t views = field.views();
    const ViewTable tab0 = field.view_table(0);
    const std::size_t P = tab0.pitch, R = tab0.rows_padded;
    const double au = double(tab0.apron_u), av = double(tab0.apron_v);
    const double cols = double(field.cols()), rows = double(field.rows());
    std::size_t levels = 1;
    while ((std::size_t(2) << (levels - 1)) <= P) ++levels;
    auto edge = [&](int a, std::size_t e) { return box.lo[a] + double(e) * h[a]; };
    constexpr std::size_t G = 32;
    const std::size_t groups = (n + G - 1) / G;
    tbb::parallel_for(std::size_t(0), groups, [&](std::size_t grp) {
        const std::size_t nn = n * n, z0 = grp * G, g_count = std::min(G, n - z0);
        std::vector<double> acc_lo(G * nn, 0.0), acc_hi(G * nn, 0.0);
        std::vector<unsigned char> empty(nn, 0);
        // Tables [level][column][slab] plus a sentinel block (+inf for min, -inf for max).
        const std::size_t sentinel = G * levels * P;
        std::vector<float> tmin(sentinel + G, 0.0f), tmax(sentinel + G, 0.0f), emin(P), emax(P);
        std::fill(tmin.begin() + std::ptrdiff_t(sentinel), tmin.end(), kInf);
        std::fill(tmax.begin() + std::ptrdiff_t(sentinel), tmax.end(), -kInf);
        double margin[G] = {};
        bool slab_empty[G] = {};
        for (std::size_t g = g_count; g < G; ++g) slab_empty[g] = true;  // padding
        for (std::size_t i = 0; i < views; ++i) {
            const ViewMatrix& mat = field.matrices()[i];
            const double w = field.weights()[i];
            const ViewTable tab = field.view_table(i);
            for (std::size_t g = 0; g < g_count; ++g) {
                if (slab_empty[g]) continue;
                double vlo, vhi;
                if (!slab_rows(mat, edge(2, z0 + g) - widen[2], edge(2, z0 + g + 1) + widen[2], rows, vlo, vhi)) {
                    slab_empty[g] = true;
                    continue;
                }
                // Virtual rows at v_lo, v_hi (interpolated) and the row centres between them.
                const double s_lo = std::clamp(vlo - 0.5 + av, 0.0, double(R - 1)),
                             s_hi = std::clamp(vhi - 0.5 + av, 0.0, double(R - 1));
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
                float big = 0.0f;
                for (std::size_t c = 0; c < P; ++c) {
                    big = std::max(big, std::max(std::abs(emin[c]), std::abs(emax[c])));
                    tmin[c * G + g] = emin[c];
                    tmax[c * G + g] = emax[c];
                }
                margin[g] += w * double(big);
            }
            for (std::size_t l = 1, span = 1; l < levels; ++l, span *= 2) {
                const float* pm = tmin.data() + (l - 1) * P * G;
                const float* pM = tmax.data() + (l - 1) * P * G;
                float* qm = tmin.data() + l * P * G;
                float* qM = tmax.data() + l * P * G;
                const std::size_t count = (P + 1 - 2 * span) * G, shift = span * G;
                for (std::size_t x = 0; x < count; ++x) {
                    qm[x] = std::min(pm[x], pm[x + shift]);
                    qM[x] = std::max(pM[x], pM[x + shift]);
                }
            }
            // Columns: u over the leaf's (widened) x-y rectangle (u does not depend on z).
            const double m0 = mat[0], m1 = mat[1], m3 = mat[3];
            for (std::size_t iy = 0; iy < n; ++iy) {
                const double y0 = edge(1, iy) - widen[1], y1 = edge(1, iy + 1) + widen[1];
                const double uy_lo = m3 + std::min(m1 * y0, m1 * y1), uy_hi = m3 + std::max(m1 * y0, m1 * y1);
                for (std::size_t ix = 0; ix < n; ++ix) {
                    const std::size_t k = iy * n + ix;
                    const double x0 = edge(0, ix) - widen[0], x1 = edge(0, ix + 1) + widen[0];
                    const double ulo = std::max(uy_lo + std::min(m0 * x0, m0 * x1) - kPixelWiden, 0.0);
                    const double uhi = std::min(uy_hi + std::max(m0 * x0, m0 * x1) + kPixelWiden, cols);
                    if (ulo > uhi) {
                        empty[k] = 1;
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
                    const float* a0 = tmin.data() + k_lo * G;
                    const float* b0 = tmin.data() + k_hi * G;
                    const float* A0 = tmax.data() + k_lo * G;
                    const float* B0 = tmax.data() + k_hi * G;
                    double* al = acc_lo.data() + k * G;
                    double* ah = acc_hi.data() + k * G;
                    // Without inner columns the interior reads hit the sentinel (+inf / -inf).
                    const float* ima = tmin.data() + (inner ? ia : sentinel);
                    const float* imb = tmin.data() + (inner ? ib : sentinel);
                    const float* iMa = tmax.data() + (inner ? ia : sentinel);
                    const float* iMb = tmax.data() + (inner ? ib : sentinel);
                    for (std::size_t g = 0; g < G; ++g) {
                        float mn = std::min(a0[g] + f_lo * (a0[G + g] - a0[g]), b0[g] + f_hi * (b0[G + g] - b0[g]));
                        float mx = std::max(A0[g] + f_lo * (A0[G + g] - A0[g]), B0[g] + f_hi * (B0[G + g] - B0[g]));
                        mn = std::min(mn, std::min(ima[g], imb[g]));
                        mx = std::max(mx, std::max(iMa[g], iMb[g]));
                        al[g] += w * double(mn);
                        ah[g] += w * double(mx);
                    }
                }
            }
        }
        // The float lerps above err by < 2 ulps of max|Q|: within the relative margin.
        store_slab_leaves(z0, g_count, nn, slab_empty, empty, acc_lo, acc_hi, margin, lo, hi);
    });
}

// Work layout: one task per z-slab of leaves runs over all views, so the slab's accumulators stay
// in cache. For parallel beam (v depends on z only, u on x and y only) a slab has one row range per
// view: its rows are reduced column-wise and put in a 1-D sparse table; each (ix, iy) has one
// column range per view, whose sparse-table query (level, two offsets) is precomputed once.
// Tried and dropped: tightening leaves with f sampled exactly on a sub-lattice plus a Lipschitz
// bound L = sum_i w_i max|grad q_i|. L is a sum of absolute per-view slopes too, so on
// Marschner-Lobb it was ~10x the true slope and narrowed the bounds by < 10% at 64 samples per leaf;
// smaller leaves pay far better.
MinMaxOctree MinMaxOctree::build(const ProjectionField& field, int depth, const ProgressCallback& progress) {
    const auto t_start = std::chrono::steady_clock::now();
    check_depth("MinMaxOctree.build", depth);
    if (depth == 0) depth = automatic_depth(field);
    const std::size_t n = std::size_t(1) << depth, cells = n * n * n;
    const std::size_t views = field.views();
    const Aabb box = field.bounds();
    double h[3], widen[3];
    for (int a = 0; a < 3; ++a) {
        h[a] = (box.hi[a] - box.lo[a]) / double(n);
        widen[a] = kBoxWiden * h[a] + 4.0 * std::numeric_limits<float>::epsilon() *
                                          std::max(std::abs(box.lo[a]), std::abs(box.hi[a]));
    }
    const Interpolation interp = field.options().interpolation;
    const int taps = kernel_taps(interp);
    const double lobe = lobe_factor(interp, 2);
    const double cols = double(field.cols()), rows = double(field.rows());
    auto edge = [&](int a, std::size_t e) { return box.lo[a] + double(e) * h[a]; };
    // Range of an affine detector coordinate c = r . x + r3 over a box.
    auto range = [](const float* r, const double lo[3], const double hi[3], double& cmin, double& cmax) {
        cmin = cmax = r[3];
        for (int a = 0; a < 3; ++a) {
            const double p = r[a] * lo[a], q = r[a] * hi[a];
            cmin += std::min(p, q);
            cmax += std::max(p, q);
        }
    };
    bool parallel_beam = true;
    for (const ViewMatrix& mat : field.matrices())
        parallel_beam = parallel_beam && mat[4] == 0.0f && mat[5] == 0.0f && mat[2] == 0.0f;
    const ViewTable tab0 = field.view_table(0);
    const std::size_t P = tab0.pitch;
    const long max_base_u = long(P) - taps, max_base_v = long(tab0.rows_padded) - taps;
    const double au = double(tab0.apron_u), av = double(tab0.apron_v);
    std::size_t levels = 1;
    while ((std::size_t(2) << (levels - 1)) <= P) ++levels;
    check_allocation("MinMaxOctree.build", double(cells) * 2 * 1.15 * sizeof(float) +
                                               (parallel_beam ? double(views) * double(n * n) * 12.0 : 0.0));
    std::vector<float> lo(cells), hi(cells);

    if (parallel_beam) {
        if (interp == Interpolation::linear) {
            build_bilinear_parallel_beam(field, n, h, widen, lo, hi);
        } else {
            // Per view and column (ix, iy): the two sparse-table entries covering its tap columns (level
            // offset included), or a = b = kNone when the column misses the detector.
            constexpr std::uint32_t kNone = 0xffffffffu;
            struct Query {
                std::uint32_t a, b;
            };
            std::vector<Query> queries(views * n * n);
            tbb::parallel_for(std::size_t(0), views, [&](std::size_t i) {
                const ViewMatrix& mat = field.matrices()[i];
                for (std::size_t iy = 0; iy < n; ++iy)
                    for (std::size_t ix = 0; ix < n; ++ix) {
                        const double blo[3] = {edge(0, ix) - widen[0], edge(1, iy) - widen[1], 0.0};
                        const double bhi[3] = {edge(0, ix + 1) + widen[0], edge(1, iy + 1) + widen[1], 0.0};
                        double ulo, uhi;
                        range(&mat[0], blo, bhi, ulo, uhi);
                        ulo = std::max(ulo - kPixelWiden, 0.0);
                        uhi = std::min(uhi + kPixelWiden, cols);
                        Query& q = queries[(i * n + iy) * n + ix];
                        if (ulo > uhi) {
                            q = {kNone, kNone};
                            continue;
                        }
                        long c0, c1;
                        tap_range(ulo - 0.5 + au, uhi - 0.5 + au, interp, max_base_u, c0, c1);
                        const std::size_t len = std::size_t(c1 - c0 + 1);
                        std::size_t l = 0;
                        while ((std::size_t(2) << l) <= len) ++l;
                        q = {std::uint32_t(l * P + std::size_t(c0)), std::uint32_t(l * P + std::size_t(c1) + 1 - (std::size_t(1) << l))};
                    }
            });
            // Tasks take G z-slabs at once, their tables interleaved ([level][column][slab]), so each
            // view's queries are read once per G slabs and the G accumulations are one vector op.
            constexpr std::size_t G = 8;
            const std::size_t groups = (n + G - 1) / G;
            tbb::parallel_for(std::size_t(0), groups, [&](std::size_t grp) {
                const std::size_t nn = n * n, z0 = grp * G, g_count = std::min(G, n - z0);
                std::vector<double> acc_lo(G * nn, 0.0), acc_hi(G * nn, 0.0);
                std::vector<unsigned char> empty(nn, 0);
                std::vector<float> tmin(G * levels * P, 0.0f), tmax(G * levels * P, 0.0f), cmin(P), cmax(P);
                double margin[G] = {};
                bool slab_empty[G] = {};
                for (std::size_t g = g_count; g < G; ++g) slab_empty[g] = true;  // padding
                for (std::size_t i = 0; i < views; ++i) {
                    const ViewMatrix& mat = field.matrices()[i];
                    const double w = field.weights()[i];
                    const ViewTable tab = field.view_table(i);
                    for (std::size_t g = 0; g < g_count; ++g) {
                        if (slab_empty[g]) continue;
                        double vlo, vhi;
                        if (!slab_rows(mat, edge(2, z0 + g) - widen[2], edge(2, z0 + g + 1) + widen[2], rows, vlo,
                                       vhi)) {
                            slab_empty[g] = true;
                            continue;
                        }
                        long r0, r1;
                        tap_range(vlo - 0.5 + av, vhi - 0.5 + av, interp, max_base_v, r0, r1);
                        // Column-wise min/max over the slab's rows: level 0 of its table.
                        std::copy_n(tab.q + std::size_t(r0) * P, P, cmin.data());
                        std::copy_n(tab.q + std::size_t(r0) * P, P, cmax.data());
                        for (long r = r0 + 1; r <= r1; ++r) {
                            const float* row = tab.q + std::size_t(r) * P;
                            for (std::size_t c = 0; c < P; ++c) {
                                cmin[c] = std::min(cmin[c], row[c]);
                                cmax[c] = std::max(cmax[c], row[c]);
                            }
                        }
                        float big = 0.0f;
                        for (std::size_t c = 0; c < P; ++c) {
                            big = std::max(big, std::max(std::abs(cmin[c]), std::abs(cmax[c])));
                            tmin[c * G + g] = cmin[c];
                            tmax[c * G + g] = cmax[c];
                        }
                        margin[g] += w * (1.0 + 2.0 * lobe) * double(big);
                    }
                    // Sparse levels for all G slabs at once (padding and empty slabs carry junk that
                    // no result reads).
                    for (std::size_t l = 1, span = 1; l < levels; ++l, span *= 2) {
                        const float* pm = tmin.data() + (l - 1) * P * G;
                        const float* pM = tmax.data() + (l - 1) * P * G;
                        float* qm = tmin.data() + l * P * G;
                        float* qM = tmax.data() + l * P * G;
                        const std::size_t count = (P + 1 - 2 * span) * G, shift = span * G;
                        for (std::size_t x = 0; x < count; ++x) {
                            qm[x] = std::min(pm[x], pm[x + shift]);
                            qM[x] = std::max(pM[x], pM[x + shift]);
                        }
                    }
                    const Query* q = queries.data() + i * nn;
                    for (std::size_t k = 0; k < nn; ++k) {
                        if (q[k].a == kNone) {
                            empty[k] = 1;
                            continue;
                        }
                        const float* ma = tmin.data() + std::size_t(q[k].a) * G;
                        const float* mb = tmin.data() + std::size_t(q[k].b) * G;
                        const float* Ma = tmax.data() + std::size_t(q[k].a) * G;
                        const float* Mb = tmax.data() + std::size_t(q[k].b) * G;
                        double* al = acc_lo.data() + k * G;
                        double* ah = acc_hi.data() + k * G;
                        for (std::size_t g = 0; g < G; ++g) {
                            const double mn = std::min(ma[g], mb[g]);
                            const double mx = std::max(Ma[g], Mb[g]);
                            al[g] += w * (mn - lobe * (mx - mn));
                            ah[g] += w * (mx + lobe * (mx - mn));
                        }
                    }
                }
                store_slab_leaves(z0, g_count, nn, slab_empty, empty, acc_lo, acc_hi, margin, lo, hi);
            });
        }
        if (progress && !progress(0.95)) throw_error<Cancelled>("MinMaxOctree.build: cancelled after the leaves");
    } else {
        // General affine views: per view, per-row sparse tables, footprint rows looped.
        std::vector<double> acc_lo(cells, 0.0), acc_hi(cells, 0.0), acc_mag(cells, 0.0);
        std::vector<unsigned char> empty(cells, 0);
        for (std::size_t i = 0; i < views; ++i) {
            const ViewMatrix& mat = field.matrices()[i];
            const double w = field.weights()[i];
            const ViewTable tab = field.view_table(i);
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
                        const double blo[3] = {edge(0, ix) - widen[0], edge(1, iy) - widen[1], edge(2, iz) - widen[2]};
                        const double bhi[3] = {edge(0, ix + 1) + widen[0], edge(1, iy + 1) + widen[1],
                                               edge(2, iz + 1) + widen[2]};
                        double ulo, uhi, vlo, vhi;
                        range(&mat[0], blo, bhi, ulo, uhi);
                        range(&mat[4], blo, bhi, vlo, vhi);
                        ulo = std::max(ulo - kPixelWiden, 0.0);
                        uhi = std::min(uhi + kPixelWiden, cols);
                        vlo = std::max(vlo - kPixelWiden, 0.0);
                        vhi = std::min(vhi + kPixelWiden, rows);
                        if (ulo > uhi || vlo > vhi) {
                            empty[leaf] = 1;
                            continue;
                        }
                        long c0, c1, r0, r1;
                        tap_range(ulo - 0.5 + au, uhi - 0.5 + au, interp, max_base_u, c0, c1);
                        tap_range(vlo - 0.5 + av, vhi - 0.5 + av, interp, max_base_v, r0, r1);
                        float mn = kInf, mx = -kInf;
                        for (long r = r0; r <= r1; ++r) {
                            float a, b;
                            rowsp[std::size_t(r)].query(std::size_t(c0), std::size_t(c1), a, b);
                            mn = std::min(mn, a);
                            mx = std::max(mx, b);
                        }
                        const double l = double(mn) - lobe * (double(mx) - double(mn));
                        const double u = double(mx) + lobe * (double(mx) - double(mn));
                        acc_lo[leaf] += w * l;
                        acc_hi[leaf] += w * u;
                        acc_mag[leaf] += w * std::max(std::abs(l), std::abs(u));
                    }
            });
            if (progress && !progress(0.95 * double(i + 1) / double(views)))
                throw_error<Cancelled>("MinMaxOctree.build: cancelled after view ", i + 1, " of ", views);
        }
        tbb::parallel_for(std::size_t(0), cells, [&](std::size_t q) {
            if (empty[q]) {
                lo[q] = kInf;
                hi[q] = -kInf;
                return;
            }
            const double margin = kSumMargin * acc_mag[q] + 1e-30;
            lo[q] = down(acc_lo[q] - margin);
            hi[q] = up(acc_hi[q] + margin);
        });
    }
    MinMaxOctree t(box, depth, std::move(lo), std::move(hi));
    t.m_build_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
    t.m_signature = signature(field);
    if (progress) progress(1.0);
    return t;
}


namespace {
// Exact trilinear range over a box (grid baseline). Along one axis, for the other coordinates
// fixed, a trilinear field is piecewise linear with breakpoints at voxel centres, so its extrema
// over [s_lo, s_hi] are at s_lo, s_hi or a voxel centre in between: the "candidates". Reducing one
// axis at a time - min over that axis' candidates of the values linearly interpolated there (the
// weights are >= 0, so interpolating the reduced envelope bounds the reduced interpolants) - gives
// a bound that excludes the voxels only the outer kernel taps would add (the hull of the taps is
// about a voxel wider per axis).
struct Candidates {
    long i0[34], i1[34];  // voxel indices (clamped like GridField's taps)
    float f[34];          // weight of i1
    int count = 0;             // 0: too many voxel centres inside (use the taps hull instead)
    long first = 0, last = 0;  // voxels read
};

Candidates candidates(double s_lo, double s_hi, long n_vox) {
    Candidates c;
    if (!(s_hi - s_lo < 30.0)) return c;
    auto add = [&](double s) {
        const double f0 = std::floor(s);
        c.i0[c.count] = std::clamp(long(f0), 0L, n_vox - 1);
        c.i1[c.count] = std::clamp(long(f0) + 1, 0L, n_vox - 1);
        c.f[c.count] = float(s - f0);
        ++c.count;
    };
    add(s_lo);
    for (double k = std::floor(s_lo) + 1; k < s_hi; k += 1.0) add(k);
    add(s_hi);
    c.first = c.i0[0];
    c.last = c.i1[c.count - 1];
    for (int k = 0; k < c.count; ++k) c.first = std::min(c.first, c.i0[k]), c.last = std::max(c.last, c.i1[k]);
    return c;
}

void trilinear_range(const float* data, const std::array<std::size_t, 3>& size, const Candidates& cx,
                     const Candidates& cy, const Candidates& cz, float& mn, float& mx) {
    const long nx = cx.last - cx.first + 1, ny = cy.last - cy.first + 1;
    float pmin[34 * 34], pmax[34 * 34], rmin[34], rmax[34];
    // z: for every (x, y) voxel column, min/max over the z candidates.
    for (long y = cy.first; y <= cy.last; ++y)
        for (long x = cx.first; x <= cx.last; ++x) {
            float a = kInf, b = -kInf;
            for (int k = 0; k < cz.count; ++k) {
                const float v0 = data[(std::size_t(cz.i0[k]) * size[1] + std::size_t(y)) * size[0] + std::size_t(x)];
                const float v1 = data[(std::size_t(cz.i1[k]) * size[1] + std::size_t(y)) * size[0] + std::size_t(x)];
                const float v = v0 + cz.f[k] * (v1 - v0);
                a = std::min(a, v);
                b = std::max(b, v);
            }
            pmin[(y - cy.first) * nx + (x - cx.first)] = a;
            pmax[(y - cy.first) * nx + (x - cx.first)] = b;
        }
    // y: per x voxel, over the y candidates of the interpolated envelopes.
    for (long x = 0; x < nx; ++x) {
        float a = kInf, b = -kInf;
        for (int k = 0; k < cy.count; ++k) {
            const long j0 = cy.i0[k] - cy.first, j1 = cy.i1[k] - cy.first;
            a = std::min(a, pmin[j0 * nx + x] + cy.f[k] * (pmin[j1 * nx + x] - pmin[j0 * nx + x]));
            b = std::max(b, pmax[j0 * nx + x] + cy.f[k] * (pmax[j1 * nx + x] - pmax[j0 * nx + x]));
        }
        rmin[x] = a;
        rmax[x] = b;
    }
    (void)ny;
    mn = kInf;
    mx = -kInf;
    for (int k = 0; k < cx.count; ++k) {
        const long i0 = cx.i0[k] - cx.first, i1 = cx.i1[k] - cx.first;
        mn = std::min(mn, rmin[i0] + cx.f[k] * (rmin[i1] - rmin[i0]));
        mx = std::max(mx, rmax[i0] + cx.f[k] * (rmax[i1] - rmax[i0]));
    }
}
}  // namespace

MinMaxOctree MinMaxOctree::build(const GridField& field, int depth, const ProgressCallback& progress) {
    const auto t_start = std::chrono::steady_clock::now();
    check_depth("MinMaxOctree.build", depth);
    if (depth == 0) depth = automatic_depth(field);
    const std::size_t n = std::size_t(1) << depth, cells = n * n * n;
    check_allocation("MinMaxOctree.build", double(cells) * 2 * 1.15 * sizeof(float));
    const Aabb box = field.bounds();
    const auto size = field.size_xyz();
    const auto vox = field.voxel_mm();
    const Interpolation interp = field.interpolation();
    const int taps = kernel_taps(interp), off = kernel_first_offset(interp);
    const double lobe = lobe_factor(interp, 3);
    const float* data = field.coefficients().data();
    double h[3], widen[3];
    for (int a = 0; a < 3; ++a) {
        h[a] = (box.hi[a] - box.lo[a]) / double(n);
        widen[a] = kBoxWiden * h[a] + 4.0 * std::numeric_limits<float>::epsilon() *
                                          std::max(std::abs(box.lo[a]), std::abs(box.hi[a]));
    }
    // Voxel index range [first, last] per axis touched by points of [c_lo, c_hi] (GridField clamps
    // every tap index into [0, n - 1]).
    auto voxels = [&](int a, double c_lo, double c_hi, long& first, long& last) {
        c_lo = std::max(c_lo, box.lo[a]);
        c_hi = std::min(c_hi, box.hi[a]);
        double s_lo = (c_lo - box.lo[a]) / vox[a] - 0.5, s_hi = (c_hi - box.lo[a]) / vox[a] - 0.5;
        if (interp == Interpolation::nearest) s_lo += 0.5, s_hi += 0.5;
        // a hair for the float -> double rounding of the sample position
        s_lo -= 1e-6;
        s_hi += 1e-6;
        const long top = long(size[a]) - 1;
        first = std::clamp(long(std::floor(s_lo)) + off, 0L, top);
        last = std::clamp(long(std::floor(s_hi)) + off + taps - 1, 0L, top);
    };
    std::vector<float> lo(cells), hi(cells);
    // Trilinear: the candidate positions of each leaf along each axis (see trilinear_range).
    std::array<std::vector<Candidates>, 3> cand;
    if (interp == Interpolation::linear)
        for (int a = 0; a < 3; ++a) {
            cand[a].resize(n);
            for (std::size_t c = 0; c < n; ++c) {
                const double c_lo = std::max(box.lo[a] + double(c) * h[a] - widen[a], box.lo[a]);
                const double c_hi = std::min(box.lo[a] + double(c + 1) * h[a] + widen[a], box.hi[a]);
                cand[a][c] = candidates((c_lo - box.lo[a]) / vox[a] - 0.5 - 1e-6, (c_hi - box.lo[a]) / vox[a] - 0.5 + 1e-6,
                                        long(size[a]));
            }
        }
    tbb::parallel_for(std::size_t(0), n, [&](std::size_t iz) {
        long z0, z1;
        voxels(2, box.lo[2] + double(iz) * h[2] - widen[2], box.lo[2] + double(iz + 1) * h[2] + widen[2], z0, z1);
        for (std::size_t iy = 0; iy < n; ++iy) {
            long y0, y1;
            voxels(1, box.lo[1] + double(iy) * h[1] - widen[1], box.lo[1] + double(iy + 1) * h[1] + widen[1], y0, y1);
            for (std::size_t ix = 0; ix < n; ++ix) {
                long x0, x1;
                voxels(0, box.lo[0] + double(ix) * h[0] - widen[0], box.lo[0] + double(ix + 1) * h[0] + widen[0],
                       x0, x1);
                float mn = kInf, mx = -kInf;
                if (interp == Interpolation::linear && cand[0][ix].count && cand[1][iy].count && cand[2][iz].count) {
                    trilinear_range(data, size, cand[0][ix], cand[1][iy], cand[2][iz], mn, mx);
                } else {
                for (long z = z0; z <= z1; ++z)
                    for (long y = y0; y <= y1; ++y) {
                        const float* row = data + (std::size_t(z) * size[1] + std::size_t(y)) * size[0];
                        for (long x = x0; x <= x1; ++x) {
                            mn = std::min(mn, row[x]);
                            mx = std::max(mx, row[x]);
                        }
                    }
                }
                const double l = double(mn) - lobe * (double(mx) - double(mn));
                const double u = double(mx) + lobe * (double(mx) - double(mn));
                const double margin = kSumMargin * std::max(std::abs(l), std::abs(u)) + 1e-30;
                const std::size_t leaf = (iz * n + iy) * n + ix;
                lo[leaf] = down(l - margin);
                hi[leaf] = up(u + margin);
            }
        }
    });
    if (progress && !progress(0.95))
        throw_error<Cancelled>("MinMaxOctree.build: cancelled after the leaves");
    MinMaxOctree t(box, depth, std::move(lo), std::move(hi));
    t.m_build_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
    t.m_signature = signature(field);
    if (progress) progress(1.0);
    return t;
}

// ---------------------------------------------------------------------------------------------
// Ray walk. For a node with ray interval [t0, t1] and centre planes c, the ray crosses the plane
// of axis a at tm_a = (c_a - o_a) / d_a. The child containing the ray at t0 has bit a set iff the
// ray is on the upper side there: for d_a > 0 iff t0 >= tm_a, for d_a < 0 iff t0 < tm_a, for
// d_a = 0 iff o_a >= c_a. Each crossing tm_a in (t0, t1), taken in order, flips bit a; the child
// intervals so partition [t0, t1] exactly (at most 4 children).

bool OctreeRayWalker::start(const MinMaxOctree& tree, const std::array<double, 3>& o,
                            const std::array<double, 3>& d, double t_min, double t_max) {
    m_tree = &tree;
    m_depth = tree.depth();
    for (int l = 0; l <= m_depth; ++l) m_levels[l] = tree.level_nodes(l);
    m_o = o;
    m_d = d;
    m_top = 0;
    const Aabb& b = tree.box();
    for (int a = 0; a < 3; ++a) {
        m_inv[a] = d[a] != 0.0 ? 1.0 / d[a] : 0.0;
        m_origin[a] = b.lo[a];
        m_extent[a] = b.hi[a] - b.lo[a];
    }
    double t0 = t_min, t1 = t_max;
    if (!clip_ray_to_box(b, o, d, t0, t1)) return false;
    m_t_enter = t0;
    m_t_exit = t1;
    m_stack[m_top++] = Entry{t0, t1, 0, 0, 0, 0, 0};
    return true;
}

void OctreeRayWalker::push_children(const Entry& e) {
    // The children's bounds are one cache line (Morton order): ask for it now, the first child is
    // popped right after this.
    const MinMaxOctree::Node* kids_nodes = m_levels[e.level + 1] + 8 * std::size_t(e.code);
    __builtin_prefetch(kids_nodes);
    __builtin_prefetch(kids_nodes + 7);
    const double scale = std::ldexp(1.0, -e.level);
    const std::uint32_t idx[3] = {e.ix, e.iy, e.iz};
    double tm[3];
    int bits[3];
    for (int a = 0; a < 3; ++a) {
        const double h = m_extent[a] * scale;
        const double c = m_origin[a] + (double(idx[a]) + 0.5) * h;
        if (m_d[a] == 0.0) {
            tm[a] = std::numeric_limits<double>::infinity();
            bits[a] = m_o[a] >= c ? 1 : 0;
        } else {
            tm[a] = (c - m_o[a]) * m_inv[a];
            bits[a] = m_d[a] > 0 ? (e.t0 >= tm[a] ? 1 : 0) : (e.t0 < tm[a] ? 1 : 0);
        }
    }
    // Crossings inside (t0, t1), sorted.
    int order[3], nc = 0;
    for (int a = 0; a < 3; ++a)
        if (tm[a] > e.t0 && tm[a] < e.t1) order[nc++] = a;
    for (int i = 1; i < nc; ++i)  // insertion sort of <= 3 entries
        for (int j = i; j > 0 && tm[order[j]] < tm[order[j - 1]]; --j) std::swap(order[j], order[j - 1]);
    Entry kids[4];
    double ts = e.t0;
    for (int s = 0; s <= nc; ++s) {
        const double te = s < nc ? tm[order[s]] : e.t1;
        kids[s] = Entry{ts, te, 2 * e.ix + std::uint32_t(bits[0]), 2 * e.iy + std::uint32_t(bits[1]),
                        2 * e.iz + std::uint32_t(bits[2]),
                        8 * e.code + std::uint32_t(bits[0] | (bits[1] << 1) | (bits[2] << 2)), e.level + 1};
        if (s < nc) bits[order[s]] ^= 1;
        ts = te;
    }
    for (int s = nc; s >= 0; --s) m_stack[m_top++] = kids[s];
}

}  // namespace d2vr
