# SPDX-License-Identifier: GPL-3.0-or-later
# The core library: every .cpp in src/ (one concept per file), no Python, no Blender.
find_package(nlohmann_json 3 CONFIG REQUIRED)
file(GLOB D2VR_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
# The GPU backend's CUDA side (src/cuda/): the kernels with -DD2VR_CUDA=ON, else a stub that says
# so (DeviceRenderer's host target needs neither the toolkit nor a GPU).
if(D2VR_CUDA)
  list(APPEND D2VR_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/src/cuda/cuda_backend.cu)
else()
  list(APPEND D2VR_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/src/cuda/cuda_backend_none.cpp)
endif()
add_library(d2vr_core STATIC ${D2VR_SOURCES})
# shaders/: the GLSL files the C++ compiles too (d2vr_kernels.glsl, d2vr_shading.glsl).
target_include_directories(d2vr_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include ${PROJECT_SOURCE_DIR}/shaders)
target_link_libraries(d2vr_core
  PUBLIC TBB::tbb glm::glm
  PRIVATE d2vr_warnings PkgConfig::FFTW3F OpenVDB::openvdb OpenImageIO::OpenImageIO hdf5::hdf5 nlohmann_json::nlohmann_json)

if(D2VR_CUDA)
  # Turing to Hopper (D2VR_CUDA_ARCHITECTURES), whole-program device code (one .cu, no device
  # linking); the CUDA runtime linked statically, so the module needs only the NVIDIA driver.
  set_target_properties(d2vr_core PROPERTIES CUDA_ARCHITECTURES "${D2VR_CUDA_ARCHITECTURES}"
                                             CUDA_SEPARABLE_COMPILATION OFF CUDA_RESOLVE_DEVICE_SYMBOLS ON)
  target_link_libraries(d2vr_core PRIVATE CUDA::cudart_static)
endif()

add_subdirectory(python)

# The float32 sampler reads a kernel row's texel pairs as 64-bit elements (projection_sampler.hpp's
# row_dot): GCC's tuning for AMD Zen and generic x86-64 keeps 4-element gathers scalar, which
# would undo that, so allow them in that file (a tuning switch only: no result changes). Not for
# float16, whose 32-bit gathers ran 10-19 % slower with it (README, "Fewer gather elements").
include(CheckCXXCompilerFlag)
check_cxx_compiler_flag(-mtune-ctrl=use_gather_4parts D2VR_HAS_GATHER_4PARTS)
if(D2VR_HAS_GATHER_4PARTS)
  set_source_files_properties(src/projection_sampler_float32.cpp PROPERTIES COMPILE_OPTIONS -mtune-ctrl=use_gather_4parts)
endif()
