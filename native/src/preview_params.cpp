// SPDX-License-Identifier: GPL-3.0-or-later
// The preview block's one member table: each entry names its GLSL type and member, says what it
// holds, and writes its floats; glsl_struct() and pack() both walk it in order.
#include <d2vr/preview_params.hpp>
#include <d2vr/transfer_function.hpp>

#include <cstddef>

namespace d2vr {

namespace {

using Pack = void (*)(const PreviewParams&, float*);

struct Member {
    const char* type;  // "mat4" (16 floats) or "vec4" (4)
    const char* name;
    const char* comment;
    Pack pack;
};

void put3(float* o, const std::array<double, 3>& v, double w) {
    o[0] = float(v[0]), o[1] = float(v[1]), o[2] = float(v[2]), o[3] = float(w);
}
void put4(float* o, const std::array<double, 4>& v) {
    for (int c = 0; c < 4; ++c) o[c] = float(v[c]);
}

const Member kMembers[] = {
    {"mat4", "mvp", "data (mm) -> clip",
     [](const PreviewParams& p, float* o) {
         for (int c = 0; c < 4; ++c)  // std140 mat4: four column vectors
             for (int r = 0; r < 4; ++r) o[4 * c + r] = float(p.mvp[4 * r + c]);
     }},
    {"vec4", "box_lo", "xyz: reconstruction box", [](const PreviewParams& p, float* o) { put3(o, p.box_lo, 0.0); }},
    {"vec4", "box_hi", "", [](const PreviewParams& p, float* o) { put3(o, p.box_hi, 0.0); }},
    {"vec4", "eye", "xyz: eye in data space; w: 1 perspective, 0 orthographic",
     [](const PreviewParams& p, float* o) { put3(o, p.eye, p.perspective ? 1.0 : 0.0); }},
    {"vec4", "view_dir", "xyz: unit view axis in data space; w: slice spacing along it (mm)",
     [](const PreviewParams& p, float* o) { put3(o, p.view_dir, p.slice_spacing_mm); }},
    {"vec4", "light", "xyz: unit light direction (data space); w: iso value",
     [](const PreviewParams& p, float* o) { put3(o, p.light, p.iso_value); }},
    {"vec4", "detector", "cols, rows, apron_u, apron_v", [](const PreviewParams& p, float* o) { put4(o, p.detector); }},
    {"vec4", "table", "pitch, rows_padded, weight scale of the view subset, K",
     [](const PreviewParams& p, float* o) { put4(o, p.table); }},
    {"vec4", "views", "first view, stride, views summed, unused", [](const PreviewParams& p, float* o) { put4(o, p.views); }},
    {"vec4", "tf", "DVR: vmin, vmax, entries, index scale (entries - 1) / (vmax - vmin); MIP: value window",
     [](const PreviewParams& p, float* o) {
         put4(o, p.tf);
         // The transfer function's own rounding of its index scale, so d2vr_tf_position is exact.
         if (p.tf[2] >= 2 && p.tf[1] > p.tf[0])
             o[3] = TransferFunction::index_scale(std::size_t(p.tf[2]), p.tf[0], p.tf[1]);
     }},
    {"vec4", "surface", "iso: rgb colour, w: shade",
     [](const PreviewParams& p, float* o) { put3(o, p.surface_color, p.shade ? 1.0 : 0.0); }},
    {"vec4", "shading", "ambient, diffuse, specular, shininess", [](const PreviewParams& p, float* o) { put4(o, p.shading); }},
    {"vec4", "grid_size", "GRID: nx, ny, nz; PROJ: finite-difference steps x, y, z (mm)",
     [](const PreviewParams& p, float* o) { put3(o, p.grid_size, 0.0); }},
};

std::size_t floats_of(const Member& m) { return m.type[0] == 'm' ? 16 : 4; }

}  // namespace

std::string PreviewParams::glsl_struct() {
    std::string s = "struct D2vrParams {\n";
    for (const Member& m : kMembers) {
        s += "  " + std::string(m.type) + " " + m.name + ";";
        if (*m.comment) s += " /* " + std::string(m.comment) + " */";
        s += "\n";
    }
    return s + "};\n";
}

std::vector<float> PreviewParams::pack() const {
    std::size_t n = 0;
    for (const Member& m : kMembers) n += floats_of(m);
    std::vector<float> out(n, 0.0f);
    std::size_t at = 0;
    for (const Member& m : kMembers) {
        m.pack(*this, out.data() + at);
        at += floats_of(m);
    }
    return out;
}

}  // namespace d2vr
