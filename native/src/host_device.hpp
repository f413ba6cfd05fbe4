// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// D2VR_HD marks a function both the C++ compiler and nvcc compile (native/src/cuda/): empty for
// the host compiler, __host__ __device__ under nvcc. Such functions use no std:: library code but
// <cmath>'s, no exceptions and no virtual calls, so the GPU backend shares them with the CPU.
#if defined(__CUDACC__)
#define D2VR_HD __host__ __device__
#else
#define D2VR_HD
#endif
