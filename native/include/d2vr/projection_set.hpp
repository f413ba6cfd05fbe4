// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// A measured (or simulated) scan: K views x V rows x U columns of line integrals, float32, stored
// [view][row][column] (row <-> z, column <-> u), plus its geometry. Validated once at construction.
#include <d2vr/geometry.hpp>

#include <cstddef>
#include <vector>

namespace d2vr {

/// Line-integral projections (already -log'ed) with their parallel-beam geometry.
class ProjectionSet {
public:
    /// \param data   K*V*U floats in [view][row][column] order (line integrals, mm * 1/mm).
    /// \param geom   angles (one per view), pixel pitch (mm), centre of rotation (pixels).
    /// Throws ShapeError / GeometryError / InvalidArgument with the offending field and value.
    ProjectionSet(std::vector<float> data, std::size_t views, std::size_t rows, std::size_t cols,
                  ParallelGeometry geom);

    std::size_t views() const { return m_views; }
    std::size_t rows() const { return m_rows; }
    std::size_t cols() const { return m_cols; }
    const std::vector<float>& data() const { return m_data; }
    const float* view(std::size_t i) const { return m_data.data() + i * m_rows * m_cols; }
    const ParallelGeometry& geometry() const { return m_geom; }
    /// Per-view world->detector matrices (pixel units, pixel centres at +0.5).
    const std::vector<ViewMatrix>& matrices() const { return m_matrices; }
    /// FBP weights w_i (radians) per view, from the geometry's weighting rule.
    const std::vector<double>& weights() const { return m_weights; }
    /// Radius (mm) of the cylinder about z that every view sees (the reconstruction circle).
    double covered_radius_mm() const;
    /// z range (mm) the detector rows cover: [z_min, z_max].
    std::array<double, 2> covered_z_mm() const;

private:
    std::vector<float> m_data;
    std::size_t m_views, m_rows, m_cols;
    ParallelGeometry m_geom;
    std::vector<ViewMatrix> m_matrices;
    std::vector<double> m_weights;
};

}  // namespace d2vr
