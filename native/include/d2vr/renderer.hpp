// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// One ray caster for every Field (D2VR, grid, analytic): isosurface, DVR, MIP and the line integral
// (DRR). Rays march on a fixed grid t_k = t_near + k dt from where they enter the field's domain,
// so culling never moves a sample and images with and without the octree are equal. Tiles run on
// TBB; the progress callback and the cancel flag are checked per tile; exceptions propagate.
// Output: premultiplied (associated) RGBA float, rows top-down. Modes:
//  - isosurface: the first k where f_k - iso and f_{k+1} - iso have opposite signs (>= 0 counts as
//    above), refined by the Illinois (safeguarded regula falsi) method until the bracket is within
//    refine_tolerance * dt; Blinn-Phong with the field's gradient as normal, two-sided (the normal
//    is flipped to face the viewer), untinted highlight, headlight by default (one model for iso,
//    DVR and the GLSL preview: shaders/d2vr_shading.glsl, docs/rendering_model.md). Unshaded:
//    flat surface colour.
//  - dvr: emission-absorption front to back, alpha_k = 1 - exp(-sigma(f_k) dt), C += T alpha c,
//    T *= 1 - alpha; rays stop once 1 - T >= early_termination (exact results below it).
//    Pre-integrated (settings.preintegrated): step k -> k+1 uses the TF's exact mean extinction
//    and extinction-weighted colour over [f_k, f_k+1] in place of sigma(f_k), c(f_k).
//  - mip: the largest finite sample; drr: the trapezoid integral of f over the samples inside the
//    domain (mm x field unit). For both, rgb = the value (mapped through value_window if set), alpha
//    = 1 where the ray met the domain.
// Structure: a generic tile walker with one integrator policy per mode (native/src/tile_walker.hpp,
// *_integrator.hpp; docs/rendering_model.md).
// Demand-driven: gradients (and ProjectionField's derivative projections) only when shading, the
// octree only when the mode can cull (iso, dvr, mip) and the field supports it, and RenderStats
// lists what was skipped and why. Both come from the field's RenderContext (render_context.hpp),
// which builds them once and reuses them for later frames.
#include <d2vr/enum_table.hpp>
#include <d2vr/camera.hpp>
#include <d2vr/field.hpp>
#include <d2vr/minmax_octree.hpp>
#include <d2vr/progress.hpp>
#include <d2vr/render_context.hpp>
#include <d2vr/render_stats.hpp>
#include <d2vr/transfer_function.hpp>
#include <d2vr/view_domain.hpp>

#include <array>
#include <atomic>
#include <cstddef>
#include <limits>
#include <string>
#include <vector>

namespace d2vr {

/// What a render shows.
enum class RenderMode { isosurface, dvr, mip, drr };
template <>
struct EnumTable<RenderMode> {
    static constexpr std::string_view what = "RenderSettings.mode", python_name = "RenderMode",
                                      glsl_prefix = "D2VR_MODE";
    static constexpr std::array entries{
        EnumEntry<RenderMode>{RenderMode::isosurface, "iso", "Iso",
                              "Isosurface: first crossing of the iso value, shaded with projection-derived gradients",
                              "isosurface"},
        EnumEntry<RenderMode>{RenderMode::dvr, "dvr", "DVR",
                              "Emission-absorption volume rendering through the transfer function"},
        EnumEntry<RenderMode>{RenderMode::mip, "mip", "MIP", "Maximum intensity projection"},
        EnumEntry<RenderMode>{RenderMode::drr, "drr", "DRR", "Line integral (digitally reconstructed radiograph)",
                              "line-integral"},
    };
};

/// Blinn-Phong parameters. The light is a direction in camera space (x right, y up, z towards
/// the viewer); the default (0, 0, 1) is a headlight.
struct Shading {
    float ambient = 0.15f, diffuse = 0.75f, specular = 0.25f, shininess = 32.0f;
    std::array<float, 3> light_camera{0.0f, 0.0f, 1.0f};
};

/// When the octree is used.
enum class CullingPolicy {
    automatic,  ///< when the mode can cull and the field supports an octree
    off,        ///< never
    on,         ///< always; InvalidArgument if the field cannot give one
};
template <>
struct EnumTable<CullingPolicy> {
    static constexpr std::string_view what = "RenderSettings.culling", python_name = "CullingPolicy",
                                      glsl_prefix = "";
    static constexpr std::array entries{
        EnumEntry<CullingPolicy>{CullingPolicy::automatic, "auto", "Auto",
                                 "Skip empty space where the mode and the field allow it", "automatic"},
        EnumEntry<CullingPolicy>{CullingPolicy::off, "off", "Off", "Never skip", "false none"},
        EnumEntry<CullingPolicy>{CullingPolicy::on, "on", "On", "Always skip (an error where the field cannot)",
                                 "true"},
    };
};

/// Everything a render needs besides the field and the camera.
struct RenderSettings {
    RenderMode mode = RenderMode::isosurface;
    /// Ray step in mm; 0 picks half the field's texel size (detector pixel or voxel) or, for fields
    /// without one, 1/256 of the box diagonal.
    double step_mm = 0.0;

    // isosurface
    double iso_value = 0.5;
    /// Bracket width to stop at, as a fraction of the step. 1e-2: on render_bench's iso frame the
    /// hits move by < 4e-4 of a step and no pixel by more than 2.3e-4 against 1e-4, with 40 %
    /// fewer refinement samples (the frame 6 % faster).
    double refine_tolerance = 1e-2;
    int refine_max_iterations = 40;
    bool shade = true;               ///< Blinn-Phong (needs gradients); false: flat colour
    std::array<float, 3> surface_color{0.9f, 0.9f, 0.9f};
    Shading shading;

    // dvr
    TransferFunction transfer;
    bool dvr_shade = false;          ///< Blinn-Phong on each sample's colour (needs gradients)
    double early_termination = 0.995;  ///< stop when accumulated opacity reaches this (<= 1)
    /// Pre-integrated DVR: each step between consecutive samples f_k, f_k+1 takes the exact
    /// integral of the transfer function over [f_k, f_k+1] (TransferFunction::segment, the field
    /// taken as linear along the step) instead of the point value at f_k, so narrow or steep TF
    /// features are not missed between samples (no slab artefacts at practical steps).
    bool preintegrated = false;

    // mip, drr
    std::array<double, 2> value_window{0.0, 0.0};  ///< rgb = (v - lo) / (hi - lo) if lo < hi, else v

    // acceleration
    CullingPolicy culling = CullingPolicy::automatic;
    int octree_depth = 0;            ///< 0: MinMaxOctree::automatic_depth
    std::size_t tile_size = 16;      ///< pixels per tile side
    std::size_t samples_per_batch = 64;  ///< largest per-ray request of one wavefront round

    // interaction (pixel_lattice.hpp): rays on every pixel_stride-th pixel (and the last row and
    // column); a block whose four corners differ by more than refine_threshold in some channel of
    // the premultiplied RGBA image (1/255 = one 8-bit level) is cast in full, the others'
    // pixels are interpolated from their corners. < 0: refine none. 1 = every pixel (exact).
    std::size_t pixel_stride = 1;
    double refine_threshold = 1.0 / 64.0;

    std::array<float, 4> background{0.0f, 0.0f, 0.0f, 0.0f};  ///< composited under (premultiplied)

    /// Throws InvalidArgument naming the first bad setting.
    void validate() const;
};

/// A float RGBA image, rows top-down, premultiplied alpha; optional per-pixel depth.
struct RenderImage {
    std::size_t width = 0, height = 0;
    std::vector<float> rgba;   ///< height * width * 4
    /// Isosurface: distance (mm) along the ray to the hit, +inf where none; empty otherwise.
    std::vector<float> depth;
};

/// Renders `context.field()` through `camera`, with the octree and gradient tables of `context`
/// (built there on first use and reused by later renders of the same context; its stages go into
/// the stats unchanged). `octree` (optional, for tests and benchmarks) is used instead of the
/// context's (it must be the octree of this field). `progress` gets the fraction of tiles done
/// (return false to cancel); `cancel` is polled once per tile and during an octree build. Throws Cancelled on cancellation; any exception of the field or the callback
/// propagates. `stats` (optional) is filled.
RenderImage render(RenderContext& context, const Camera& camera, const RenderSettings& settings,
                   RenderStats* stats = nullptr, const ProgressCallback& progress = {},
                   const std::atomic<bool>* cancel = nullptr, const MinMaxOctree* octree = nullptr);
/// The same with a context made for this call only (nothing is kept for the next frame).
RenderImage render(const Field& field, const Camera& camera, const RenderSettings& settings,
                   RenderStats* stats = nullptr, const ProgressCallback& progress = {},
                   const std::atomic<bool>* cancel = nullptr, const MinMaxOctree* octree = nullptr);

/// Sort-last rendering (issue 14): a ray's part z0 <= z < z1 (z1 included where closed_top: the
/// top slab, so a sample exactly at the domain's top is owned once).
struct RaySegment {
    double z0 = -std::numeric_limits<double>::infinity(), z1 = std::numeric_limits<double>::infinity();
    bool closed_top = true;
};

/// One segment's share of every ray, before the background: what composite() merges.
///  - iso: rgba = the shaded hit colour and 1, or 0 where no hit; depth = the hit's t (+inf: none)
///  - dvr: rgba = premultiplied colour C and transmittance T of the segment; depth = t of its first
///    sample (+inf: the ray has none there), the order in which segments composite
///  - mip: rgba = (max, 1) where the segment has a sample inside the domain, else (0, 0)
///  - drr: rgba = (the segment's part of the integral, 1 / 0 as for mip)
struct PartialImage {
    RenderMode mode = RenderMode::isosurface;
    std::size_t width = 0, height = 0;
    std::vector<float> rgba;   ///< height * width * 4
    std::vector<float> depth;  ///< height * width
};

/// Renders the samples of `context.field()` whose z lies in `segment`, on the lattice of the
/// unsplit render: every ray is clipped to `lattice` (the whole set's domain: ViewDomain::of(set),
/// or FieldDomain of the whole field), not to the field's own domain, so sample k sits at the same
/// t as in the unsplit render. The field must give the whole field's values inside the segment
/// widened by one step (a ProjectionField of slab_subset(set, slab_rows(set, z0, z1, step))).
/// Pairs and steps across the segment's ends belong to one segment: iso evaluates the sample
/// after its last, pre-integrated DVR and DRR the one before its first. Composited over every
/// segment (composite, finish_partial) this is render()'s image to float rounding, with one
/// exception: DVR's early termination sees one segment's opacity only (exact for
/// early_termination = 1).
PartialImage render_partial(RenderContext& context, const Camera& camera, const RenderSettings& settings,
                            const RayDomain& lattice, const RaySegment& segment, RenderStats* stats = nullptr,
                            const ProgressCallback& progress = {}, const std::atomic<bool>* cancel = nullptr);

/// Merges the partial images of two adjacent segments (in either order; each ray's order comes
/// from depth): dvr front over back (C = Cf + Tf Cb, T = Tf Tb), mip the max, drr the sum, iso the
/// nearer hit. Adjacent: a tree reduction must merge neighbours (DVR's "over" is associative, not
/// commutative). Throws InvalidArgument where modes or sizes differ.
PartialImage composite(const PartialImage& a, const PartialImage& b);

/// The image of a (fully composited) partial image: the background and value window of
/// `settings` applied as render() applies them.
RenderImage finish_partial(const PartialImage& partial, const RenderSettings& settings);

/// The step render() uses for step_mm = 0 (half a texel, or 1/256 of the box diagonal).
double default_step_mm(const Field& field);
/// The unit direction towards the light in world space: shading.light_camera (camera space)
/// turned by the camera's rotation (matrix_world's normalised axes); the zero vector stays zero.
std::array<double, 3> light_direction_world(const Camera& camera, const Shading& shading);

/// Why render() would not cull this scene ("disabled", "not useful for drr ...", "not available
/// for <field>"), or "" when it would use an octree (given one, `have_octree`, or built). Throws
/// InvalidArgument for culling = on with a field that has no octree and none given. The one
/// culling rule: RenderContext::octree_for asks it.
std::string culling_skip_reason(const Field& field, const RenderSettings& settings, bool have_octree = false);

}  // namespace d2vr
