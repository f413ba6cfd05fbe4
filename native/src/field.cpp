// SPDX-License-Identifier: GPL-3.0-or-later
#include "ray_box.hpp"

#include <d2vr/error.hpp>
#include <d2vr/field.hpp>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <vector>

namespace d2vr {

CellLattice CellLattice::over(const Aabb& box, std::size_t n) {
    CellLattice c;
    c.box = box;
    c.n = n;
    for (int a = 0; a < 3; ++a) {
        c.h[a] = (box.hi[a] - box.lo[a]) / double(n);
        c.widen[a] = 1e-5 * c.h[a] + 4.0 * std::numeric_limits<float>::epsilon() *
                                         std::max(std::abs(box.lo[a]), std::abs(box.hi[a]));
    }
    return c;
}

Aabb CellLattice::cell(std::size_t ix, std::size_t iy, std::size_t iz) const {
    const std::size_t idx[3] = {ix, iy, iz};
    Aabb b;
    for (int a = 0; a < 3; ++a) {
        b.lo[a] = edge(a, idx[a]) - widen[a];
        b.hi[a] = edge(a, idx[a] + 1) + widen[a];
    }
    return b;
}

std::array<float, 2> Field::range_over(const Aabb&) const {
    throw_error<InvalidArgument>("Field.range_over: field '", name(),
                                 "' has no min-max bounds; expected a field with has_range_bounds() (ProjectionField, "
                                 "GridField, or one that overrides range_over)");
}

std::array<float, 2> Field::range_over_as_one_cell(const Aabb& box) const {
    CellLattice one;
    one.box = box;
    one.n = 1;
    one.h = box.size();
    float lo, hi;
    range_over_cells(one, &lo, &hi);
    return {lo, hi};
}

bool Field::tighten_cells(const CellLattice&, float*, float*, const ProgressCallback&) const { return false; }

const std::vector<std::size_t>& Field::view_stages() const {
    static const std::vector<std::size_t> none;
    return none;
}

void Field::range_over_cells_staged(const CellLattice&, float*, float*, std::int16_t*, float*,
                                    const ProgressCallback&) const {
    throw_error<InvalidArgument>("Field.range_over_cells_staged: field '", name(),
                                 "' has no view stages; expected a field whose view_stages() is not empty");
}

void Field::range_over_cells(const CellLattice& cells, float* lo, float* hi, const ProgressCallback& progress) const {
    const std::size_t n = cells.n;
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n * n), [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t zy = r.begin(); zy < r.end(); ++zy) {
            for (std::size_t ix = 0; ix < n; ++ix) {
                const auto b = range_over(cells.cell(ix, zy % n, zy / n));
                lo[zy * n + ix] = b[0];
                hi[zy * n + ix] = b[1];
            }
        }
    });
    if (progress && !progress(0.95)) throw_error<Cancelled>("Field.range_over_cells: cancelled after the leaves");
}

void Field::values_on_slice(double z, std::size_t nx, std::size_t ny, double x0, double dx, double y0, double dy,
                            float* out) const {
    const std::size_t n = nx * ny;
    std::vector<float> p(3 * n);
    for (std::size_t j = 0; j < ny; ++j)
        for (std::size_t i = 0; i < nx; ++i) {
            float* q = &p[3 * (j * nx + i)];
            q[0] = static_cast<float>(x0 + static_cast<double>(i) * dx);
            q[1] = static_cast<float>(y0 + static_cast<double>(j) * dy);
            q[2] = static_cast<float>(z);
        }
    values(p.data(), n, out);
}

void Field::values_along_ray(const std::array<float, 3>& o, const std::array<float, 3>& d, float t0, float dt,
                             std::size_t n, float* out) const {
    std::vector<float> p(3 * n);
    for (std::size_t k = 0; k < n; ++k) {
        const float t = t0 + static_cast<float>(k) * dt;
        for (int a = 0; a < 3; ++a) p[3 * k + a] = o[a] + t * d[a];
    }
    values(p.data(), n, out);
}

bool clip_ray_to_box(const Aabb& box, const std::array<double, 3>& o, const std::array<double, 3>& d, double& t0,
                     double& t1) {
    return detail::clip_to_box(box.lo.data(), box.hi.data(), o.data(), d.data(), t0, t1);
}

bool Field::clip_ray(const std::array<double, 3>& o, const std::array<double, 3>& d, double& t0, double& t1) const {
    return clip_ray_to_box(bounds(), o, d, t0, t1);
}

}  // namespace d2vr
