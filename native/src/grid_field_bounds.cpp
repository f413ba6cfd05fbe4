// SPDX-License-Identifier: GPL-3.0-or-later
// The grid baseline's range bounds: GridField::range_over_cells, what its min-max octree's leaves
// hold. A grid value interpolates the voxels (or B-spline coefficients) its kernel's taps read, so
// over a cell it lies in the hull of the voxels the taps of the cell's points touch, widened for
// Catmull-Rom's negative lobes by |N| (M - m) with |N| <= 61/128 in 3-D (field_bounds.hpp); for
// trilinear the exact range below is tighter. Rounding: see field_bounds.hpp.
#include "field_bounds.hpp"

#include <d2vr/error.hpp>
#include <d2vr/grid_field.hpp>

#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <vector>

namespace d2vr {

using detail::kInf;
using detail::kSumMargin;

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

void GridField::range_over_cells(const CellLattice& cells, float* lo, float* hi,
                                 const ProgressCallback& progress) const {
    const std::size_t n = cells.n;
    // The lattice's box is the grid's own box for the octree; a sub-box (range_over) clips the
    // voxel ranges to the grid.
    const Aabb& box = m_box;
    const Aabb& lat = cells.box;
    const auto size = m_size;
    const auto vox = m_voxel;
    const Interpolation interp = m_interp;
    const int taps = kernel_taps(interp), off = kernel_first_offset(interp);
    const double lobe = detail::lobe_factor(interp, 3);
    const float* data = coefficients().data();
    const auto& h = cells.h;
    const auto& widen = cells.widen;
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
    // Trilinear: the candidate positions of each leaf along each axis (see trilinear_range).
    std::array<std::vector<Candidates>, 3> cand;
    if (interp == Interpolation::linear)
        for (int a = 0; a < 3; ++a) {
            cand[a].resize(n);
            for (std::size_t c = 0; c < n; ++c) {
                const double c_lo = std::max(lat.lo[a] + double(c) * h[a] - widen[a], box.lo[a]);
                const double c_hi = std::min(lat.lo[a] + double(c + 1) * h[a] + widen[a], box.hi[a]);
                cand[a][c] = candidates((c_lo - box.lo[a]) / vox[a] - 0.5 - 1e-6, (c_hi - box.lo[a]) / vox[a] - 0.5 + 1e-6,
                                        long(size[a]));
            }
        }
    tbb::parallel_for(std::size_t(0), n, [&](std::size_t iz) {
        long z0, z1;
        voxels(2, lat.lo[2] + double(iz) * h[2] - widen[2], lat.lo[2] + double(iz + 1) * h[2] + widen[2], z0, z1);
        for (std::size_t iy = 0; iy < n; ++iy) {
            long y0, y1;
            voxels(1, lat.lo[1] + double(iy) * h[1] - widen[1], lat.lo[1] + double(iy + 1) * h[1] + widen[1], y0, y1);
            for (std::size_t ix = 0; ix < n; ++ix) {
                long x0, x1;
                voxels(0, lat.lo[0] + double(ix) * h[0] - widen[0], lat.lo[0] + double(ix + 1) * h[0] + widen[0],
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
                lo[leaf] = detail::round_down(l - margin);
                hi[leaf] = detail::round_up(u + margin);
            }
        }
    });
    if (progress && !progress(0.95))
        throw_error<Cancelled>("MinMaxOctree.build: cancelled after the leaves");
}

std::array<float, 2> GridField::range_over(const Aabb& box) const {
    for (int a = 0; a < 3; ++a)  // no point of the box inside the grid: empty
        if (box.hi[a] < m_box.lo[a] || box.lo[a] > m_box.hi[a]) return {kInf, -kInf};
    return range_over_as_one_cell(box);
}

}  // namespace d2vr
