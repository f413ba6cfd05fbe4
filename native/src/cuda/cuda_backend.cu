// SPDX-License-Identifier: GPL-3.0-or-later
// The CUDA side of DeviceRenderer (-DD2VR_CUDA=ON): the field's tables in device memory, one
// thread per pixel running device_kernels.hpp's render_pixel (the host target runs the very same
// function), one per point for values. Every CUDA call is checked; a failure becomes a
// ResourceError naming the call and CUDA's message, never a wrong image.
#include "cuda_backend.hpp"

#include <d2vr/error.hpp>

#include <cuda_runtime.h>

#include <algorithm>
#include <cmath>
#include <limits>

namespace d2vr::detail {

namespace {

void check(cudaError_t e, const char* call) {
    if (e != cudaSuccess)
        throw_error<ResourceError>("DeviceRenderer (CUDA): ", call, " failed: ", cudaGetErrorName(e), ": ",
                                   cudaGetErrorString(e));
}

/// A device allocation freed with its owner.
template <class T>
struct DeviceArray {
    T* p = nullptr;
    std::size_t n = 0;
    DeviceArray() = default;
    explicit DeviceArray(std::size_t count) : n(count) {
        if (count) check(cudaMalloc(reinterpret_cast<void**>(&p), count * sizeof(T)), "cudaMalloc");
    }
    DeviceArray(const DeviceArray&) = delete;
    DeviceArray& operator=(const DeviceArray&) = delete;
    DeviceArray(DeviceArray&& o) noexcept : p(o.p), n(o.n) { o.p = nullptr, o.n = 0; }
    DeviceArray& operator=(DeviceArray&& o) noexcept {
        std::swap(p, o.p);
        std::swap(n, o.n);
        return *this;
    }
    ~DeviceArray() {
        if (p) cudaFree(p);
    }
    void upload(const T* src, std::size_t count, std::size_t offset = 0) {
        check(cudaMemcpy(p + offset, src, count * sizeof(T), cudaMemcpyHostToDevice), "cudaMemcpy (to the GPU)");
    }
    void download(T* dst, std::size_t count) const {
        check(cudaMemcpy(dst, p, count * sizeof(T), cudaMemcpyDeviceToHost), "cudaMemcpy (from the GPU)");
    }
};

__global__ void pixel_kernel(device::Scene sc, int row0, int row1, float* rgba, float* depth) {
    const int i = int(blockIdx.x * blockDim.x + threadIdx.x), j = row0 + int(blockIdx.y * blockDim.y + threadIdx.y);
    if (i >= int(sc.cam.width) || j >= row1) return;
    const std::size_t p = std::size_t(j) * std::size_t(sc.cam.width) + std::size_t(i);
    device::render_pixel(sc, i, j, rgba + 4 * p, depth ? depth + p : nullptr);
}

__global__ void value_kernel(device::FieldView f, const float* pts, std::size_t n, float* out) {
    const std::size_t k = std::size_t(blockIdx.x) * blockDim.x + threadIdx.x;
    if (k >= n) return;
    float v;
    out[k] = device::field_value(f, pts[3 * k], pts[3 * k + 1], pts[3 * k + 2], v) ? v : NAN;
}

}  // namespace

struct CudaTables {
    device::FieldView f;  // pointers into the arrays below
    DeviceArray<float> tables, matrices, weights;
};

std::string cuda_unavailable_reason() {
    int n = 0;
    const cudaError_t e = cudaGetDeviceCount(&n);
    if (e != cudaSuccess) return std::string("no CUDA device: ") + cudaGetErrorString(e);
    if (n == 0) return "no CUDA device";
    return "";
}

std::shared_ptr<CudaTables> cuda_upload(const device::FieldView& meta, const std::vector<const float*>& views,
                                        const float* matrices, const float* weights) {
    const std::string why = cuda_unavailable_reason();
    if (!why.empty()) throw_error<ResourceError>("DeviceRenderer: the CUDA target is not available: ", why);
    auto t = std::make_shared<CudaTables>();
    const std::size_t stride = std::size_t(meta.rows_padded) * std::size_t(meta.pitch), V = views.size();
    std::size_t free_b = 0, total_b = 0;
    check(cudaMemGetInfo(&free_b, &total_b), "cudaMemGetInfo");
    const double need = double(V) * double(stride) * sizeof(float);
    if (need > 0.9 * double(free_b))
        throw_error<ResourceError>("DeviceRenderer (CUDA): the tables need ", need / 1e9, " GB of GPU memory; ",
                                   double(free_b) / 1e9, " GB are free");
    t->tables = DeviceArray<float>(V * stride);
    for (std::size_t i = 0; i < V; ++i) t->tables.upload(views[i], stride, i * stride);
    t->matrices = DeviceArray<float>(12 * V);
    t->matrices.upload(matrices, 12 * V);
    t->weights = DeviceArray<float>(V);
    t->weights.upload(weights, V);
    t->f = meta;
    t->f.tables = t->tables.p;
    t->f.matrices = t->matrices.p;
    t->f.weights = t->weights.p;
    return t;
}

void cuda_render(const CudaTables& t, const device::Scene& scene, float* rgba, float* depth, std::size_t band_rows,
                 const ProgressCallback& progress, double* kernel_seconds) {
    device::Scene sc = scene;
    sc.f = t.f;
    const std::size_t w = std::size_t(sc.cam.width), h = std::size_t(sc.cam.height);
    DeviceArray<float> tf(4 * sc.s.tf.n), out(4 * w * h), dep(depth ? w * h : 0);
    tf.upload(sc.s.tf.table, tf.n);
    sc.s.tf.table = tf.p;
    struct Event {  // destroyed on every path out, a throwing check's included
        cudaEvent_t e = nullptr;
        Event() { check(cudaEventCreate(&e), "cudaEventCreate"); }
        ~Event() { cudaEventDestroy(e); }
    } start, stop;
    double seconds = 0;
    for (std::size_t r0 = 0; r0 < h; r0 += band_rows) {
        const std::size_t r1 = std::min(h, r0 + band_rows);
        const dim3 block(16, 8), grid(unsigned((w + 15) / 16), unsigned((r1 - r0 + 7) / 8));
        check(cudaEventRecord(start.e), "cudaEventRecord");
        pixel_kernel<<<grid, block>>>(sc, int(r0), int(r1), out.p, depth ? dep.p : nullptr);
        check(cudaGetLastError(), "the pixel kernel's launch");
        check(cudaEventRecord(stop.e), "cudaEventRecord");
        check(cudaEventSynchronize(stop.e), "the pixel kernel");
        float ms = 0;
        check(cudaEventElapsedTime(&ms, start.e, stop.e), "cudaEventElapsedTime");
        seconds += 1e-3 * double(ms);
        if (progress && !progress(double(r1) / double(h))) throw_error<Cancelled>("DeviceRenderer.render: cancelled");
    }
    if (kernel_seconds) *kernel_seconds = seconds;
    out.download(rgba, out.n);
    if (depth) dep.download(depth, dep.n);
}

void cuda_values(const CudaTables& t, const float* p, std::size_t n, float* out) {
    if (n == 0) return;
    DeviceArray<float> pts(3 * n), vals(n);
    pts.upload(p, 3 * n);
    value_kernel<<<unsigned((n + 255) / 256), 256>>>(t.f, pts.p, n, vals.p);
    check(cudaGetLastError(), "the value kernel's launch");
    check(cudaDeviceSynchronize(), "the value kernel");
    vals.download(out, n);
}

}  // namespace d2vr::detail
