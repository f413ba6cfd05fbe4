// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// The slice preview's per-draw uniform block (addon/preview, shaders/d2vr_slice_frag.glsl), laid
// out once: the GLSL struct the shaders declare and the std140 packing Python uploads are both
// generated from one member table in preview_params.cpp (vec4 and mat4 members only, so std140
// needs no padding rules). Python fills the fields (what each means per mode) and passes the
// block's text and bytes through.
#include <array>
#include <string>
#include <vector>

namespace d2vr {

/// What one draw of the slice preview needs, in data space (mm); see glsl_struct() for the layout.
struct PreviewParams {
    std::array<double, 16> mvp{};            ///< data (mm) -> clip, row-major 4x4
    std::array<double, 3> box_lo{}, box_hi{};  ///< the reconstruction box (mm)
    std::array<double, 3> eye{};             ///< eye in data space (mm)
    bool perspective = true;                 ///< false: orthographic
    std::array<double, 3> view_dir{};        ///< unit view axis in data space
    double slice_spacing_mm = 0.0;           ///< slice spacing along view_dir (mm)
    std::array<double, 3> light{};           ///< unit direction towards the light, data space
    double iso_value = 0.0;
    std::array<double, 4> detector{};        ///< cols, rows, apron_u, apron_v
    std::array<double, 4> table{};           ///< pitch, rows_padded, weight scale of the views summed, K
    std::array<double, 4> views{};           ///< first view, stride, views summed, unused
    /// DVR: vmin, vmax, entries (pack() adds TransferFunction::index_scale as w); MIP: window lo, hi
    std::array<double, 4> tf{};
    std::array<double, 3> surface_color{};   ///< iso colour
    bool shade = true;                       ///< iso: Blinn-Phong
    std::array<double, 4> shading{};         ///< ambient, diffuse, specular, shininess
    std::array<double, 3> grid_size{};       ///< GRID: nx, ny, nz; PROJ: finite-difference steps (mm)

    /// The GLSL declaration "struct D2vrParams { ... };" of the block pack() fills.
    static std::string glsl_struct();
    /// The block's bytes as floats in std140 order (mat4 as four column vectors).
    std::vector<float> pack() const;
};

}  // namespace d2vr
