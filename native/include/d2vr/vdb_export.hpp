// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// OpenVDB export of the grid baseline (or any field sampled on a grid) as a FloatGrid "density"
// (class fog volume), so Blender imports it as a Volume object placed exactly over the box.
// Transform: voxel (i, j, k) (x, y, z index) has its centre at world lo + (i + 0.5) h, and OpenVDB
// puts voxel centres at index * voxel size: the transform is scale(h) then translate(lo + h / 2)
// (an affine scale when h is not cubic), times world_scale (mm -> file units).
// Sparse: background 0; voxels with |v| <= tolerance (and NaN ones) stay inactive. The file is
// written durably (atomic_file.hpp): to a temporary beside it, fsync'd, read back whole and
// compared with what was written, then renamed into place; a failed export (full disk, file-size
// limit) throws IoError with the OS reason and leaves an existing file unchanged.
#include <d2vr/field.hpp>
#include <d2vr/grid_field.hpp>
#include <d2vr/progress.hpp>

#include <array>
#include <cstdint>
#include <filesystem>
#include <string>
#include <utility>
#include <vector>

namespace d2vr {

/// What goes into the .vdb.
struct VdbExportOptions {
    std::string grid_name = "density";
    double tolerance = 0.0;        ///< |value| <= tolerance (after clamping/scaling): inactive
    bool clamp_negative = false;   ///< FBP undershoot below 0 -> 0 (Blender densities are >= 0)
    double value_scale = 1.0;      ///< multiplies every value (e.g. 1/mm -> Blender density)
    double world_scale = 1.0;      ///< file units per mm (1: millimetres, 0.001: metres)
    bool with_gradient = false;    ///< also a Vec3 grid of grad f (1/mm^2, covariant)
    std::string gradient_name = "gradient";
    /// Extra metadata on the density grid: strings (source, filter, ...) and numbers (K, ...).
    /// Always written: d2vr_units, d2vr_world_unit, d2vr_box_lo_mm/hi_mm, d2vr_resolution,
    /// d2vr_tolerance, d2vr_value_scale; for a field or GridField also d2vr_field (its name).
    std::vector<std::pair<std::string, std::string>> metadata;
    std::vector<std::pair<std::string, double>> metadata_numbers;
};

/// What was written.
struct VdbExportReport {
    std::filesystem::path path;
    std::size_t voxels = 0;            ///< nx * ny * nz
    std::size_t active_voxels = 0;     ///< stored (|v| > tolerance, finite)
    std::size_t nan_voxels = 0;        ///< non-finite values left inactive
    std::size_t clamped_negative = 0;  ///< values < 0 set to 0 (clamp_negative)
    std::array<double, 3> voxel_size{0, 0, 0};  ///< file units (mm * world_scale)
    std::array<double, 3> translation{0, 0, 0}; ///< world of voxel (0,0,0)'s centre, file units
    Aabb box;                          ///< the grid's box, file units
    std::uintmax_t file_bytes = 0;
    double seconds = 0.0;
};

/// Exports a grid given as data [z][y][x] over a box. gradient_zyx (optional): 3 floats per
/// voxel (xyz), same order; else, with with_gradient, central differences (one-sided at faces).
VdbExportReport export_vdb(const float* data_zyx, std::array<std::size_t, 3> size_xyz, const Aabb& box,
                           const std::filesystem::path& path, const VdbExportOptions& options = {},
                           const float* gradient_zyx = nullptr);

/// Exports the grid baseline: its voxels, box and (if asked) central-difference gradients.
VdbExportReport export_vdb(const GridField& grid, const std::filesystem::path& path,
                           const VdbExportOptions& options = {});

/// Samples any field at the voxel centres of an nx x ny x nz grid over box (and its gradients,
/// if asked), then exports. Progress over z slices; false cancels (Cancelled, nothing written).
VdbExportReport export_field_vdb(const Field& field, std::array<std::size_t, 3> size_xyz, const Aabb& box,
                                 const std::filesystem::path& path, const VdbExportOptions& options = {},
                                 const ProgressCallback& progress = {});

/// A float or Vec3 grid read back from a .vdb (for tests and inspection): dense over the active
/// bounding box of index space, [z][y][x] (times `components`, interleaved), background where inactive.
struct VdbGrid {
    std::size_t components = 1;                      ///< 1 (FloatGrid) or 3 (Vec3SGrid)
    std::vector<float> data_zyx;
    std::array<std::size_t, 3> size_xyz{0, 0, 0};
    std::array<std::int64_t, 3> index_min{0, 0, 0};  ///< index of data element 0
    std::array<double, 3> voxel_size{0, 0, 0};
    std::array<double, 3> translation{0, 0, 0};      ///< world of index (0,0,0)
    std::size_t active_voxels = 0;
    std::vector<std::pair<std::string, std::string>> metadata;  ///< every entry, as text
};

/// Reads the float or Vec3 float grid `name` of a .vdb. Throws IoError if missing or of another type.
VdbGrid read_vdb_grid(const std::filesystem::path& path, const std::string& name = "density");

}  // namespace d2vr
