// SPDX-License-Identifier: GPL-3.0-or-later
// DeviceRenderer: what the pixel kernel (device_kernels.hpp) is given, checked and flattened here
// once for both targets, and the host target's loop (TBB over rows of pixels). The CUDA target's
// copies and launches are cuda/cuda_backend.cu's.
#include "cuda/cuda_backend.hpp"
#include "device_kernels.hpp"
#include "sampler_geometry.hpp"

#include <d2vr/device_renderer.hpp>
#include <d2vr/error.hpp>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <limits>
#include <vector>

namespace d2vr {

static_assert(device::kViewBlock == int(sampler::kViewBlock), "the kernel sums views in the sampler's blocks");

namespace {

using Clock = std::chrono::steady_clock;
double seconds_since(Clock::time_point t0) {
    return std::chrono::duration<double>(Clock::now() - t0).count();
}

constexpr const char* kWhere = "DeviceRenderer";

device::FieldView field_meta(const ProjectionField& field) {
    if (field.options().interpolation != Interpolation::linear)
        throw_error<InvalidArgument>(kWhere, ": interpolation '", to_string(field.options().interpolation),
                                     "' is not supported by the device kernels; expected 'linear'");
    const ViewTable t0 = field.view_table(0, false);
    device::FieldView f;
    f.views = int(field.views());
    f.pitch = int(t0.pitch);
    f.rows_padded = int(t0.rows_padded);
    const int taps = kernel_taps(Interpolation::linear);  // the clamp of Geometry1's max_base
    f.max_base_u = int(t0.pitch) - taps;
    f.max_base_v = int(t0.rows_padded) - taps;
    f.cols = float(field.cols());
    f.rows = float(field.rows());
    f.apron_u = float(t0.apron_u);
    f.apron_v = float(t0.apron_v);
    f.projective = field.projective();
    const Aabb& b = field.bounds();
    const auto h = field.finite_difference_steps_mm();
    for (int a = 0; a < 3; ++a) {
        f.box_lo[a] = b.lo[a];
        f.box_hi[a] = b.hi[a];
        f.fd_step[a] = float(h[a]);
    }
    return f;
}

device::SceneSettings scene_settings(const ProjectionField& field, const Camera& cam, const RenderSettings& s) {
    s.validate();
    auto refuse = [](const char* what, const std::string& got, const char* expected) {
        throw_error<InvalidArgument>(kWhere, ".render: ", what, " ", got,
                                     " is not supported by the device kernels; expected ", expected);
    };
    device::SceneSettings d;
    switch (s.mode) {
        case RenderMode::isosurface: d.mode = device::Mode::isosurface; break;
        case RenderMode::dvr: d.mode = device::Mode::dvr; break;
        case RenderMode::mip: d.mode = device::Mode::mip; break;
        case RenderMode::drr: d.mode = device::Mode::drr; break;
    }
    if (s.pixel_stride != 1) refuse("RenderSettings.pixel_stride", std::to_string(s.pixel_stride), "1");
    const bool gradients = (s.mode == RenderMode::isosurface && s.shade) || (s.mode == RenderMode::dvr && s.dvr_shade);
    if (gradients && field.options().gradient != GradientMethod::finite_difference)
        refuse("ProjectionFieldOptions.gradient", "'" + to_string(field.options().gradient) + "' (for shading)",
               "'finite-difference'");
    d.dt = s.step_mm > 0 ? s.step_mm : default_step_mm(field);
    d.iso = float(s.iso_value);
    d.refine_tolerance = s.refine_tolerance;
    d.refine_max_iterations = s.refine_max_iterations;
    d.shade = s.shade;
    d.dvr_shade = s.dvr_shade;
    d.preintegrated = s.preintegrated;
    for (int c = 0; c < 3; ++c) d.surface[c] = s.surface_color[c];
    d.k = {double(s.shading.ambient), double(s.shading.diffuse), double(s.shading.specular),
           double(s.shading.shininess)};
    const auto L = light_direction_world(cam, s.shading);
    d.light = device::vec3{L[0], L[1], L[2]};
    d.tf = detail::lut_view(s.transfer);
    d.et_transmittance = float(1.0 - s.early_termination);
    for (int c = 0; c < 4; ++c) d.background[c] = s.background[c];
    d.window[0] = s.value_window[0];
    d.window[1] = s.value_window[1];
    return d;
}

}  // namespace

struct DeviceRenderer::Impl {
    device::FieldView host;                    // host target: the field's own memory (or `copy`)
    std::vector<float> copy;                   // tables, where the field's are not one float array
    std::shared_ptr<detail::CudaTables> cuda;  // CUDA target
};

std::string DeviceRenderer::cuda_unavailable_reason() {
    return detail::cuda_unavailable_reason();
}

DeviceRenderer::DeviceRenderer(const ProjectionField& field, DeviceTarget target)
    : m_field(field), m_target(target), m(std::make_unique<Impl>()) {
    device::FieldView f = field_meta(field);
    f.matrices = field.matrices().front().data();  // std::array<float, 12> per view, contiguous
    f.weights = field.weights().data();
    static_assert(sizeof(ViewMatrix) == 12 * sizeof(float));
    // The views' tables (float16: decoded copies, alive until copied below or uploaded).
    std::vector<ViewTable> tables;
    std::vector<const float*> views(field.views());
    tables.reserve(field.views());
    for (std::size_t i = 0; i < field.views(); ++i) {
        tables.push_back(field.view_table(i, false));
        views[i] = tables.back().q;
    }
    const std::size_t stride = std::size_t(f.rows_padded) * std::size_t(f.pitch);
    if (target == DeviceTarget::cuda) {
        m->cuda = detail::cuda_upload(f, views, f.matrices, f.weights);
        return;
    }
    bool contiguous = true;
    for (std::size_t i = 0; i < views.size() && contiguous; ++i) contiguous = views[i] == views[0] + i * stride;
    if (contiguous) {
        f.tables = views[0];
    } else {
        m->copy.resize(views.size() * stride);
        for (std::size_t i = 0; i < views.size(); ++i)
            std::memcpy(m->copy.data() + i * stride, views[i], stride * sizeof(float));
        f.tables = m->copy.data();
    }
    m->host = f;
}

DeviceRenderer::~DeviceRenderer() = default;

RenderImage DeviceRenderer::render(const Camera& camera, const RenderSettings& settings, DeviceRenderTiming* timing,
                                   const ProgressCallback& progress) const {
    const auto t_start = Clock::now();
    device::Scene sc;
    camera.validate();
    sc.cam = detail::camera_frame(camera);
    sc.s = scene_settings(m_field, camera, settings);
    RenderImage img;
    img.width = camera.resolution_x;
    img.height = camera.resolution_y;
    img.rgba.assign(4 * img.width * img.height, 0.0f);
    const bool iso = settings.mode == RenderMode::isosurface;
    if (iso) img.depth.assign(img.width * img.height, std::numeric_limits<float>::infinity());
    const std::size_t band = (img.height + kBands - 1) / kBands;
    double kernel_s = 0;
    if (m_target == DeviceTarget::cuda) {
        detail::cuda_render(*m->cuda, sc, img.rgba.data(), iso ? img.depth.data() : nullptr, band, progress, &kernel_s);
    } else {
        sc.f = m->host;
        const int w = int(img.width);
        for (std::size_t r0 = 0; r0 < img.height; r0 += band) {
            const auto t_band = Clock::now();
            const std::size_t r1 = std::min(img.height, r0 + band);
            tbb::parallel_for(tbb::blocked_range<std::size_t>(r0, r1),
                              [&](const tbb::blocked_range<std::size_t>& rows) {
                                  for (std::size_t j = rows.begin(); j != rows.end(); ++j)
                                      for (int i = 0; i < w; ++i) {
                                          const std::size_t p = j * img.width + std::size_t(i);
                                          device::render_pixel(sc, i, int(j), img.rgba.data() + 4 * p,
                                                               iso ? img.depth.data() + p : nullptr);
                                      }
                              });
            kernel_s += seconds_since(t_band);
            if (progress && !progress(double(r1) / double(img.height)))
                throw_error<Cancelled>("DeviceRenderer.render: cancelled");
        }
    }
    if (timing) *timing = {kernel_s, seconds_since(t_start)};
    return img;
}

void DeviceRenderer::values(const float* p_world, std::size_t n, float* out) const {
    if (m_target == DeviceTarget::cuda) return detail::cuda_values(*m->cuda, p_world, n, out);
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 1024), [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t k = r.begin(); k != r.end(); ++k) {
            float v;
            out[k] = device::field_value(m->host, p_world[3 * k], p_world[3 * k + 1], p_world[3 * k + 2], v)
                         ? v
                         : std::numeric_limits<float>::quiet_NaN();
        }
    });
}

}  // namespace d2vr
