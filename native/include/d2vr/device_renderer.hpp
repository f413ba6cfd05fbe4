// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// The optional GPU backend (issue 15): brute-force D2VR ray casting of a ProjectionField, one
// thread per pixel, every sample on the ray grid evaluated (no octree: a GPU has the look-ups to
// spare). The per-pixel work is native/src/device_kernels.hpp, compiled twice: for Target::cuda by
// nvcc (CMake -DD2VR_CUDA=ON; off by default, so no build or test needs the CUDA toolkit or a
// GPU) and for Target::host by the C++ compiler (TBB over pixels), which is what the tests run
// everywhere and hold the CUDA target to. Images are those of render() up to float rounding:
// same sample grid, same sums, same refinement, shading and compositing rules.
//
// Supported: every mode (isosurface shaded or flat; DVR point-sampled or pre-integrated, shaded
// or not; MIP; DRR); parallel and cone beam; linear interpolation, float32 or float16 tables;
// finite-difference gradients. Anything else (other kernels, spectral gradients for shading,
// pixel strides) is refused with InvalidArgument naming the setting, never rendered differently.
#include <d2vr/camera.hpp>
#include <d2vr/enum_table.hpp>
#include <d2vr/progress.hpp>
#include <d2vr/projection_field.hpp>
#include <d2vr/renderer.hpp>

#include <memory>
#include <string>

namespace d2vr {

/// Where a DeviceRenderer runs its kernels.
enum class DeviceTarget { host, cuda };
template <>
struct EnumTable<DeviceTarget> {
    static constexpr std::string_view what = "DeviceRenderer target", python_name = "DeviceTarget", glsl_prefix = "";
    static constexpr std::array entries{
        EnumEntry<DeviceTarget>{DeviceTarget::host, "host", "Host", "The CPU (TBB over pixels)", "cpu"},
        EnumEntry<DeviceTarget>{DeviceTarget::cuda, "cuda", "CUDA", "An NVIDIA GPU (a build with -DD2VR_CUDA=ON)",
                                "gpu"},
    };
};

/// Timings of one DeviceRenderer::render.
struct DeviceRenderTiming {
    double kernel_seconds = 0;  ///< the pixel kernel alone (CUDA: between events on the stream)
    double total_seconds = 0;   ///< the whole call (scene set-up, transfers, kernel)
};

/// A ProjectionField made ready for the pixel kernel on one target (CUDA: its tables copied to the
/// GPU once, here). The field must outlive it.
class DeviceRenderer {
public:
    /// "" when Target::cuda can run here, else why not ("built without CUDA (-DD2VR_CUDA=OFF)",
    /// "no CUDA device: ...").
    static std::string cuda_unavailable_reason();
    static bool cuda_available() { return cuda_unavailable_reason().empty(); }

    /// InvalidArgument for a field the kernel does not support (interpolation other than linear);
    /// ResourceError for Target::cuda where cuda_unavailable_reason() is not empty or the GPU's
    /// memory is short.
    DeviceRenderer(const ProjectionField& field, DeviceTarget target);
    ~DeviceRenderer();
    DeviceRenderer(const DeviceRenderer&) = delete;
    DeviceRenderer& operator=(const DeviceRenderer&) = delete;

    DeviceTarget target() const { return m_target; }
    /// Renders as render(field, camera, settings) would (see the header comment for what is
    /// supported); InvalidArgument naming an unsupported setting. The image is cast in bands of
    /// rows (about kBands of them): `progress` gets the fraction done after each band and cancels
    /// (Cancelled) by returning false.
    RenderImage render(const Camera& camera, const RenderSettings& settings, DeviceRenderTiming* timing = nullptr,
                       const ProgressCallback& progress = {}) const;
    static constexpr std::size_t kBands = 32;
    /// f at n points (xyz packed) into out[n], NaN outside the domain (Field::values).
    void values(const float* p_world, std::size_t n, float* out) const;

private:
    struct Impl;
    const ProjectionField& m_field;
    DeviceTarget m_target;
    std::unique_ptr<Impl> m;
};

}  // namespace d2vr
