// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// The grid baseline: a voxel volume over a box, with trilinear or tricubic (Catmull-Rom)
// interpolation and central-difference gradients (six extra interpolated samples, step one voxel,
// as the seed's grid DVR). Voxel (i, j, k) has its centre at lo + (i + 0.5, j + 0.5, k + 0.5) * h;
// data is [z][y][x]. Points outside the box are NaN. Built either by FBP onto the grid from a
// ProjectionField (`reconstruct`, multithreaded) or from any volume (e.g. a real CT).
// Interpolation: nearest, trilinear, tricubic Catmull-Rom, or cubic B-spline (prefiltered).
#include <d2vr/field.hpp>
#include <d2vr/interpolation.hpp>

#include <d2vr/progress.hpp>

#include <algorithm>
#include <array>
#include <vector>

namespace d2vr {

/// A voxel grid sampled as a continuous field.
class GridField final : public Field {
public:
    /// \param data  nz*ny*nx floats, [z][y][x]; \param box  the region the voxels tile.
    GridField(std::vector<float> data, std::array<std::size_t, 3> size_xyz, Aabb box,
              Interpolation interpolation = Interpolation::linear);

    /// FBP onto an nx x ny x nz grid over box: each voxel centre sampled from the field.
    static GridField reconstruct(const Field& field, std::array<std::size_t, 3> size_xyz,
                                 const Aabb& box, Interpolation interpolation = Interpolation::linear,
                                 const ProgressCallback& progress = {});

    void values(const float* p_world, std::size_t n, float* out) const override;
    void gradients(const float* p_world, std::size_t n, float* out) const override;
    Aabb bounds() const override { return m_box; }
    double lookups_per_value() const override;
    double sampling_pitch_mm() const override { return std::min({m_voxel[0], m_voxel[1], m_voxel[2]}); }
    std::string name() const override;
    /// A grid bounds its range over boxes by the voxels its kernel's taps read
    /// (grid_field_bounds.cpp; exact for trilinear).
    bool has_range_bounds() const override { return true; }
    std::array<float, 2> range_over(const Aabb& box) const override;
    void range_over_cells(const CellLattice& cells, float* lo, float* hi,
                          const ProgressCallback& progress = {}) const override;

    const std::vector<float>& data() const { return m_data; }
    /// What the interpolation kernel weights: the prefiltered coefficients for B-splines, else the
    /// voxels themselves (the octree bounds these, [z][y][x]).
    const std::vector<float>& coefficients() const {
        return m_interp == Interpolation::bspline ? m_coeff : m_data;
    }
    std::array<std::size_t, 3> size_xyz() const { return m_size; }
    std::array<double, 3> voxel_mm() const { return m_voxel; }
    Interpolation interpolation() const { return m_interp; }
    /// A copy sampled with another interpolation (shares nothing; the data is copied).
    GridField with_interpolation(Interpolation interpolation) const;
    /// Seconds the FBP reconstruction took (0 if built from data).
    double reconstruction_seconds() const { return m_recon_seconds; }

private:
    float sample(double x, double y, double z) const;

    std::vector<float> m_data;
    std::vector<float> m_coeff;  // B-spline coefficients (bspline only)
    std::array<std::size_t, 3> m_size;
    Aabb m_box;
    std::array<double, 3> m_voxel;
    Interpolation m_interp;
    double m_recon_seconds = 0.0;
};

}  // namespace d2vr
