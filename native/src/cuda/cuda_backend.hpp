// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// What DeviceRenderer (device_renderer.cpp) asks of the CUDA side: no CUDA type crosses this
// header, so the rest of the library compiles with the C++ compiler alone. cuda_backend.cu
// implements it (-DD2VR_CUDA=ON); cuda_backend_none.cpp says why it cannot (the default build).
#include "../device_kernels.hpp"

#include <d2vr/progress.hpp>

#include <cstddef>
#include <memory>
#include <string>
#include <vector>

namespace d2vr::detail {

/// A field's tables, view matrices and weights in GPU memory (defined in cuda_backend.cu).
struct CudaTables;

/// "" when a CUDA device can run the kernels, else why not.
std::string cuda_unavailable_reason();

/// Copies the field to the GPU: `meta` says everything but where the data is, `views[i]` points at
/// view i's rows_padded x pitch floats, `matrices` at 12 floats per view, `weights` at one float
/// per view. ResourceError if there is no device or its memory is short.
std::shared_ptr<CudaTables> cuda_upload(const device::FieldView& meta, const std::vector<const float*>& views,
                                        const float* matrices, const float* weights);

/// Renders `scene` (its FieldView is replaced by the uploaded one; scene.s.tf's table is in host
/// memory, copied per call) into rgba (w x h x 4) and depth (w x h, or null), one kernel launch per
/// band of `band_rows` rows, `progress` called after each (false: Cancelled).
void cuda_render(const CudaTables& tables, const device::Scene& scene, float* rgba, float* depth, std::size_t band_rows,
                 const ProgressCallback& progress, double* kernel_seconds);

/// f at n points (xyz packed) into out[n], NaN outside the domain.
void cuda_values(const CudaTables& tables, const float* p, std::size_t n, float* out);

}  // namespace d2vr::detail
