// SPDX-License-Identifier: GPL-3.0-or-later
// The CUDA side of a build without CUDA (-DD2VR_CUDA=OFF, the default): DeviceRenderer's host
// target works, the CUDA target says why it cannot.
#include "cuda_backend.hpp"

#include <d2vr/error.hpp>

namespace d2vr::detail {

struct CudaTables {};

std::string cuda_unavailable_reason() {
    return "built without CUDA (configure with -DD2VR_CUDA=ON)";
}

std::shared_ptr<CudaTables> cuda_upload(const device::FieldView&, const std::vector<const float*>&, const float*,
                                        const float*) {
    throw_error<ResourceError>("DeviceRenderer: the CUDA target is not available: ", cuda_unavailable_reason());
}

void cuda_render(const CudaTables&, const device::Scene&, float*, float*, std::size_t, const ProgressCallback&,
                 double*) {
    throw_error<ResourceError>("DeviceRenderer: the CUDA target is not available: ", cuda_unavailable_reason());
}

void cuda_values(const CudaTables&, const float*, std::size_t, float*) {
    throw_error<ResourceError>("DeviceRenderer: the CUDA target is not available: ", cuda_unavailable_reason());
}

}  // namespace d2vr::detail
