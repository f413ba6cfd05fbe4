// SPDX-License-Identifier: GPL-3.0-or-later
// The ray caster. Work is organised so a D2VR sample's K look-ups stay vectorised:
//  - tiles (tile_size^2 rays) run in parallel on TBB; inside a tile the rays advance together in
//    "wavefront" rounds: every live ray asks for its next samples (about 256 / live rays of them,
//    so one sample each while the tile is full), all requests of the tile go to ONE Field::values
//    call (vectorised across rays), and each ray then consumes its values in order. Rays that hit
//    or terminate waste nothing while the tile is full, and little once few rays are left.
//  - samples sit on the fixed grid t_k = t_near + k dt (points computed in double, then rounded
//    to float), so with or without culling a sample k is the very same float point and gives the
//    very same value: images with and without the octree are equal, not merely close.
//  - the octree walk decides which k are evaluated. DVR/MIP skip culled nodes outright (alpha = 0
//    exactly there / no sample can raise the maximum). The isosurface needs more care, because the
//    crossing test compares consecutive samples: a culled node has all its values on one known side
//    of the iso value (or none, if empty), so consecutive culled nodes with compatible sides are
//    merged into one run and only the run's first and last samples are evaluated. Every pair
//    (k, k+1) that could change sign then has both values, and interior pairs of a run cannot.
//  - iso refinement (Illinois) and gradients at the hits are batched over the tile's rays.
//  - pre-integrated DVR composites steps between consecutive samples, so each visible run is
//    widened by one sample on each side (the steps into and out of it).
// Where: the tiles, rays, rounds and octree walk are the generic TileWalker (tile_walker.hpp); what
// a mode does with its samples is its integrator, a template policy of the walker (iso_, dvr_,
// mip_, drr_integrator.hpp, each with its own per-ray state); Blinn-Phong is shading.hpp, compiled
// from the GLSL preview's source. This file: names, validation, what a scene needs, whether a
// scene can cull (culling_skip_reason), statistics; the octree and the gradient tables come from
// the field's RenderContext (render_context.cpp: depth, build once, reuse).
#include "drr_integrator.hpp"
#include "dvr_integrator.hpp"
#include "iso_integrator.hpp"
#include "mip_integrator.hpp"
#include "pixel_passes.hpp"
#include "tile_walker.hpp"

#include <d2vr/error.hpp>
#include <d2vr/grid_field.hpp>
#include <d2vr/projection_field.hpp>
#include <d2vr/renderer.hpp>

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cmath>
#include <cstdint>

namespace d2vr {

// ---------------------------------------------------------------------------------------------
// Names and validation

void RenderSettings::validate() const {
    const char* w = "RenderSettings.validate";
    if (!(step_mm >= 0) || !std::isfinite(step_mm))
        throw_error<InvalidArgument>(w, ": step_mm must be >= 0 (0 = automatic) and finite; got ", step_mm);
    if (!std::isfinite(iso_value))
        throw_error<InvalidArgument>(w, ": iso_value must be finite; got ", iso_value);
    if (!(refine_tolerance > 0 && refine_tolerance <= 1))
        throw_error<InvalidArgument>(w, ": refine_tolerance must be in (0, 1] (fraction of the step); got ",
                                     refine_tolerance);
    if (refine_max_iterations < 0 || refine_max_iterations > 200)
        throw_error<InvalidArgument>(w, ": refine_max_iterations must be in 0..200; got ", refine_max_iterations);
    if (!(early_termination > 0 && early_termination <= 1))
        throw_error<InvalidArgument>(w, ": early_termination must be in (0, 1]; got ", early_termination);
    if (tile_size < 1 || tile_size > 1024)
        throw_error<InvalidArgument>(w, ": tile_size must be in 1..1024; got ", tile_size);
    if (pixel_stride < 1 || pixel_stride > 64)
        throw_error<InvalidArgument>(w, ": pixel_stride must be in 1..64 (1 = every pixel); got ", pixel_stride);
    if (std::isnan(refine_threshold))
        throw_error<InvalidArgument>(w, ": refine_threshold must be a number (< 0: never refine); got NaN");
    if (samples_per_batch < 1 || samples_per_batch > 4096)
        throw_error<InvalidArgument>(w, ": samples_per_batch must be in 1..4096; got ", samples_per_batch);
    if (octree_depth < 0 || octree_depth > MinMaxOctree::kMaxDepth)
        throw_error<InvalidArgument>(w, ": octree_depth must be in 0..", MinMaxOctree::kMaxDepth,
                                     " (0 = automatic); got ", octree_depth);
    if (!(shading.shininess >= 0))
        throw_error<InvalidArgument>(w, ": shading.shininess must be >= 0; got ", shading.shininess);
    if (!std::isfinite(value_window[0]) || !std::isfinite(value_window[1]))
        throw_error<InvalidArgument>(w, ": value_window must be finite; got [", value_window[0], ", ",
                                     value_window[1], "]");
    // Premultiplied RGBA composited as C + T * background: a NaN would fill every pixel a ray
    // leaves transparent, and alpha outside [0, 1] is not an opacity (colour may exceed 1: HDR).
    if (!std::isfinite(background[0]) || !std::isfinite(background[1]) || !std::isfinite(background[2]) ||
        !(background[3] >= 0.0f && background[3] <= 1.0f))
        throw_error<InvalidArgument>(w, ": background must be finite premultiplied RGBA with alpha in [0, 1]; got (",
                                     background[0], ", ", background[1], ", ", background[2], ", ", background[3], ")");
    for (int c = 0; c < 3; ++c)
        if (!std::isfinite(surface_color[c]) || !std::isfinite(shading.light_camera[c]))
            throw_error<InvalidArgument>(w, ": surface_color and light_camera must be finite; got (", surface_color[0],
                                         ", ", surface_color[1], ", ", surface_color[2], ") and (",
                                         shading.light_camera[0], ", ", shading.light_camera[1], ", ",
                                         shading.light_camera[2], ")");
}

double default_step_mm(const Field& field) {
    const double t = field.sampling_pitch_mm();
    if (t > 0 && std::isfinite(t)) return 0.5 * t;
    const auto s = field.bounds().size();
    const double diag = std::sqrt(s[0] * s[0] + s[1] * s[1] + s[2] * s[2]);
    return diag > 0 ? diag / 256.0 : 1.0;
}

std::array<double, 3> light_direction_world(const Camera& camera, const Shading& shading) {
    const auto& m = camera.matrix_world;
    const auto& l = shading.light_camera;
    std::array<double, 3> L{0, 0, 0};  // R * light_camera with R the normalised rotation of matrix_world
    for (int row = 0; row < 3; ++row) {
        double acc = 0;
        for (int col = 0; col < 3; ++col) {
            const double n = std::sqrt(m[col] * m[col] + m[4 + col] * m[4 + col] + m[8 + col] * m[8 + col]);
            acc += (n > 0 ? m[4 * row + col] / n : 0.0) * double(l[col]);
        }
        L[row] = acc;
    }
    const double n = std::sqrt(L[0] * L[0] + L[1] * L[1] + L[2] * L[2]);
    if (n > 0)
        for (double& x : L) x /= n;
    return L;
}

namespace {

using Clock = std::chrono::steady_clock;
double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

}  // namespace

std::string culling_skip_reason(const Field& field, const RenderSettings& settings, bool have_octree) {
    const RenderMode mode = settings.mode;
    if (settings.culling == CullingPolicy::off) return "disabled";
    if (mode == RenderMode::drr) return "not useful for drr (every sample counts)";
    // MIP culls with its seeds (pixel_passes.hpp): a node whose bound lies under the floor its
    // neighbours' maxima give is skipped at once. Unseeded, the running maximum rose too late to
    // pay for the walk (Marschner-Lobb: 1.13 s with the octree, 1.11 s without); seeded, the first
    // frame with its octree build already costs less (ML 0.17 + 0.62 s against 1.11 s; Shepp-Logan
    // 0.18 + 0.68 s against 1.03 s), so `auto` culls MIP too.
    if (mode == RenderMode::dvr) {
        const auto& t = settings.transfer.table();
        bool any_clear = false, any_opaque = false;
        for (std::size_t k = 3; k < t.size(); k += 4) {
            any_clear = any_clear || t[k] == 0.0f;
            any_opaque = any_opaque || t[k] > 0.0f;
        }
        if (!any_opaque) return "transfer function is transparent everywhere";
        if (!any_clear) return "transfer function has no transparent value range";
    }
    if (!have_octree && !MinMaxOctree::supports(field)) {
        if (settings.culling == CullingPolicy::on)
            throw_error<InvalidArgument>("render: culling is on but field '", field.name(),
                                         "' has no min-max octree; expected a field that bounds its range "
                                         "(ProjectionField, GridField), or culling = off/auto");
        return "not available for " + field.name();
    }
    return {};
}

RenderImage render(const Field& field, const Camera& camera, const RenderSettings& settings, RenderStats* stats,
                   const ProgressCallback& progress, const std::atomic<bool>* cancel, const MinMaxOctree* octree) {
    RenderContext context(field);
    return render(context, camera, settings, stats, progress, cancel, octree);
}

namespace {

struct SegmentSpec {
    const RayDomain* lattice;
    RaySegment segment;
};

RenderImage render_impl(RenderContext& context, const Camera& camera, const RenderSettings& settings, RenderStats* stats_out,
                        const ProgressCallback& progress, const std::atomic<bool>* cancel, const MinMaxOctree* octree,
                        const SegmentSpec* seg) {
    const auto t_start = Clock::now();
    const Field& field = context.field();
    camera.validate();
    settings.validate();
    RenderStats st;
    st.mode = to_string(settings.mode);
    st.field_name = field.name();
    const double dt = settings.step_mm > 0 ? settings.step_mm : default_step_mm(field);
    {
        // A ray inside the field's box is at most its diagonal long: refuse steps that would put
        // more samples on it than the per-ray limit below, rather than cut rays short.
        const auto sz = field.bounds().size();
        const double diag = std::sqrt(sz[0] * sz[0] + sz[1] * sz[1] + sz[2] * sz[2]);
        if (!(diag / dt <= 1e9))
            throw_error<InvalidArgument>("render: step_mm = ", dt, " mm puts up to ", diag / dt,
                                         " samples on a ray across the field's box (diagonal ", diag,
                                         " mm); expected at most 1e9. Use a larger step");
    }
    st.step_mm = dt;
    const RenderMode mode = settings.mode;

    // What this scene needs.
    const bool shade_iso = mode == RenderMode::isosurface && settings.shade;
    const bool shade_dvr = mode == RenderMode::dvr && settings.dvr_shade;
    const bool need_gradients = shade_iso || shade_dvr;
    if (need_gradients) {
        st.stages.push_back(context.prepare_gradients());
    } else {
        const std::string why = mode == RenderMode::isosurface ? "unshaded iso"
                                : mode == RenderMode::dvr      ? "unshaded dvr"
                                                               : to_string(mode);
        st.skipped.push_back("gradients: not needed (" + why + ")");
        st.stages.push_back({"derivative projections", 0.0, true, "not needed (" + why + ")"});
    }
    if (mode == RenderMode::mip || mode == RenderMode::drr)
        st.skipped.push_back("transfer function: not needed (" + to_string(mode) + ")");

    // Octree only where culling can pay: the context decides and builds (or reuses) it; an octree
    // given by the caller replaces the context's.
    std::shared_ptr<const MinMaxOctree> held;
    const MinMaxOctree* tree = nullptr;
    StageStats tree_stage{"octree build", 0.0, true, ""};
    std::string no_tree;
    if (octree) {
        if (!octree->built_for(field))
            throw_error<InvalidArgument>("render: octree was built for field '", octree->field_name(),
                                         "'; expected the octree of this field '", field.name(),
                                         "' (its bounds would cull the wrong samples). Build one with "
                                         "MinMaxOctree.build(field) or leave octree unset");
        no_tree = culling_skip_reason(field, settings, true);
        if (no_tree.empty()) tree = octree;
        tree_stage.note = no_tree.empty() ? std::string("given by the caller") : no_tree;
    } else {
        RenderContext::OctreeUse use = context.octree_for(camera, settings, cancel);
        held = std::move(use.tree);
        tree = held.get();
        tree_stage = std::move(use.stage);
        no_tree = std::move(use.skip_reason);
    }
    st.stages.push_back(std::move(tree_stage));
    if (!tree)
        st.skipped.push_back("octree: " + no_tree);
    else
        st.octree_depth = tree->depth();

    detail::TileContext c{};
    c.field = &field;
    c.camera = detail::camera_frame(camera);
    c.s = &settings;
    c.tree = tree;
    c.dt = dt;
    c.inv_dt = 1.0 / dt;
    c.width = camera.resolution_x;
    c.height = camera.resolution_y;
    c.light_world = light_direction_world(camera, settings.shading);

    if (seg) {
        c.lattice = seg->lattice;
        c.seg_z0 = seg->segment.z0;
        c.seg_z1 = seg->segment.z1;
        c.seg_closed_top = seg->segment.closed_top;
        c.partial = true;
        c.after = mode == RenderMode::isosurface ? 1 : 0;
        c.before = mode == RenderMode::drr || (mode == RenderMode::dvr && settings.preintegrated) ? 1 : 0;
    }
    const std::size_t W = c.width, H = c.height;
    const bool with_depth = mode == RenderMode::isosurface || seg;
    check_allocation("render", double(W) * double(H) * 4.0 * sizeof(float) * (with_depth ? 1.25 : 1.0));
    RenderImage img;
    img.width = W;
    img.height = H;
    img.rgba.assign(W * H * 4, 0.0f);
    if (with_depth) img.depth.assign(W * H, std::numeric_limits<float>::infinity());
    const auto t_render = Clock::now();
    auto render_rects = [&](const std::vector<detail::TileRect>& tiles, const ProgressCallback& report) {
        switch (mode) {
            case RenderMode::isosurface: return detail::render_rects<detail::IsoIntegrator>(c, img, tiles, report, cancel);
            case RenderMode::dvr: return detail::render_rects<detail::DvrIntegrator>(c, img, tiles, report, cancel);
            case RenderMode::mip: return detail::render_rects<detail::MipIntegrator>(c, img, tiles, report, cancel);
            case RenderMode::drr: return detail::render_rects<detail::DrrIntegrator>(c, img, tiles, report, cancel);
        }
        return detail::Counters{};
    };
    const bool seed_mip = mode == RenderMode::mip && tree && !seg;
    const detail::PixelPasses passes = detail::render_pixel_passes(c, img, settings, seed_mip, render_rects, progress);
    const detail::Counters& total = passes.total;
    const std::size_t ntiles = passes.tiles;
    const std::string& render_note = passes.note;
    st.rays = passes.rays;
    st.pixels_interpolated = passes.interpolated;
    st.blocks = passes.blocks;
    st.blocks_refined = passes.blocks_refined;
    st.pixels_recast = passes.recast;
    st.stages.push_back({"render", seconds_since(t_render), false, render_note});
    st.rays_in_domain = total.in_domain;
    st.samples = total.samples;
    st.refinement_samples = total.refine;
    st.gradient_evaluations = total.grads;
    st.projection_lookups = double(total.samples - total.sided) * field.lookups_per_value() + total.sided_lookups;
    st.sign_test_samples = total.sided;
    st.bracket_resolves = total.resolved;
    st.cells_visited = total.visited;
    st.cells_culled = total.culled;
    st.leaves_sampled = total.leaves;
    st.samples_skipped = total.skipped;
    st.boundary_samples = total.boundary;
    st.early_terminations = total.early;
    st.iso_hits = total.hits;
    st.tiles = ntiles;
    st.total_seconds = seconds_since(t_start);
    if (stats_out) *stats_out = std::move(st);
    return img;
}

}  // namespace

RenderImage render(RenderContext& context, const Camera& camera, const RenderSettings& settings, RenderStats* stats,
                   const ProgressCallback& progress, const std::atomic<bool>* cancel, const MinMaxOctree* octree) {
    return render_impl(context, camera, settings, stats, progress, cancel, octree, nullptr);
}

PartialImage render_partial(RenderContext& context, const Camera& camera, const RenderSettings& settings,
                            const RayDomain& lattice, const RaySegment& segment, RenderStats* stats,
                            const ProgressCallback& progress, const std::atomic<bool>* cancel) {
    if (std::isnan(segment.z0) || std::isnan(segment.z1) || !(segment.z0 < segment.z1))
        throw_error<InvalidArgument>("render_partial: segment [", segment.z0, ", ", segment.z1,
                                     ") mm; expected z0 < z1 (infinite ends allowed)");
    if (settings.pixel_stride != 1)
        throw_error<InvalidArgument>("render_partial: RenderSettings.pixel_stride is ", settings.pixel_stride,
                                     "; expected 1 (a segment's partial image is composited pixel by pixel, so "
                                     "every pixel must be cast)");
    const SegmentSpec spec{&lattice, segment};
    RenderImage img = render_impl(context, camera, settings, stats, progress, cancel, nullptr, &spec);
    PartialImage p;
    p.mode = settings.mode;
    p.width = img.width;
    p.height = img.height;
    p.rgba = std::move(img.rgba);
    p.depth = std::move(img.depth);
    return p;
}

PartialImage composite(const PartialImage& a, const PartialImage& b) {
    if (a.mode != b.mode || a.width != b.width || a.height != b.height)
        throw_error<InvalidArgument>("composite: partial images of ", to_string(a.mode), " ", a.width, "x", a.height, " and ",
                                     to_string(b.mode), " ", b.width, "x", b.height, "; expected the same mode and size");
    const std::size_t n = a.width * a.height;
    if (a.rgba.size() != 4 * n || b.rgba.size() != 4 * n || a.depth.size() != n || b.depth.size() != n)
        throw_error<InvalidArgument>("composite: a partial image's rgba / depth do not hold ", n, " pixels");
    PartialImage out = a;
    for (std::size_t p = 0; p < n; ++p) {
        const float* x = &a.rgba[4 * p];
        const float* y = &b.rgba[4 * p];
        float* o = &out.rgba[4 * p];
        const bool a_first = !(b.depth[p] < a.depth[p]);
        out.depth[p] = std::min(a.depth[p], b.depth[p]);
        switch (a.mode) {
            case RenderMode::isosurface:
                if (!a_first) std::copy_n(y, 4, o);
                break;
            case RenderMode::dvr: {
                const float* f = a_first ? x : y;
                const float* k = a_first ? y : x;
                for (int c = 0; c < 3; ++c) o[c] = f[c] + f[3] * k[c];
                o[3] = f[3] * k[3];
                break;
            }
            case RenderMode::mip:
                o[0] = x[1] > 0 && y[1] > 0 ? std::max(x[0], y[0]) : (x[1] > 0 ? x[0] : y[0]);
                o[1] = std::max(x[1], y[1]);
                break;
            case RenderMode::drr:
                o[0] = float(double(x[0]) + double(y[0]));
                o[1] = std::max(x[1], y[1]);
                break;
        }
    }
    return out;
}

RenderImage finish_partial(const PartialImage& partial, const RenderSettings& settings) {
    settings.validate();
    const std::size_t n = partial.width * partial.height;
    if (partial.rgba.size() != 4 * n || partial.depth.size() != n)
        throw_error<InvalidArgument>("finish_partial: rgba / depth do not hold ", n, " pixels");
    if (partial.mode != settings.mode)
        throw_error<InvalidArgument>("finish_partial: a ", to_string(partial.mode), " partial image with settings for ",
                                     to_string(settings.mode), "; expected the same mode");
    RenderImage img;
    img.width = partial.width;
    img.height = partial.height;
    img.rgba.resize(4 * n);
    if (partial.mode == RenderMode::isosurface) img.depth = partial.depth;
    for (std::size_t p = 0; p < n; ++p) {
        const float* x = &partial.rgba[4 * p];
        float* px = &img.rgba[4 * p];
        switch (partial.mode) {
            case RenderMode::isosurface:
                if (x[3] > 0)
                    std::copy_n(x, 4, px);
                else
                    std::copy_n(settings.background.data(), 4, px);
                break;
            case RenderMode::dvr: detail::write_dvr_pixel(px, x, x[3], settings); break;
            case RenderMode::mip:
            case RenderMode::drr: detail::write_value_pixel(px, x[1] > 0, double(x[0]), settings); break;
        }
    }
    return img;
}

}  // namespace d2vr
