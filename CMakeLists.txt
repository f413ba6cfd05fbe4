# SPDX-License-Identifier: GPL-3.0-or-later
cmake_minimum_required(VERSION 3.25)
project(d2vr VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_FLAGS_RELEASE "-O3 -DNDEBUG")
list(APPEND CMAKE_MODULE_PATH "${CMAKE_CURRENT_SOURCE_DIR}/cmake"
     "/usr/lib/x86_64-linux-gnu/cmake/OpenVDB")

option(D2VR_NATIVE_ARCH "Tune for this CPU (-march=native); OFF: D2VR_PORTABLE_ARCH" ON)
# The self-contained wheel runs on users' CPUs: Blender 4.2+ itself needs SSE4.2, i.e. x86-64-v2.
set(D2VR_PORTABLE_ARCH "x86-64-v2" CACHE STRING "-march= when D2VR_NATIVE_ARCH is OFF")
option(D2VR_BUILD_TESTS "Build the native tests and register every ctest" ON)
set(D2VR_OIIO_SDK_DIR "" CACHE PATH
    "OpenImageIO from scripts/oiio_sdk.py (the self-contained wheel) instead of the system's")
option(D2VR_SANITIZE "Build with AddressSanitizer + UndefinedBehaviorSanitizer" OFF)
option(D2VR_BUILD_BENCH "Build Google Benchmark binaries" ON)
option(D2VR_FUZZ "Build the libFuzzer targets (clang; `make fuzz`)" OFF)
# The optional GPU backend (native/include/d2vr/device_renderer.hpp): off by default, so neither
# the build nor `make test` needs the CUDA toolkit or a GPU.
option(D2VR_CUDA "Build DeviceRenderer's CUDA target with nvcc" OFF)
set(D2VR_CUDA_ARCHITECTURES "75;80;86;89;90" CACHE STRING "CUDA architectures of the GPU backend (-DD2VR_CUDA=ON; CUDA 13 starts at 75)")
if(D2VR_CUDA)
  enable_language(CUDA)
  find_package(CUDAToolkit REQUIRED)
  set(CMAKE_CUDA_STANDARD 17)  # CMake 3.25 knows no C++20 dialect for nvcc; the .cu needs only 17
  set(CMAKE_CUDA_STANDARD_REQUIRED ON)
endif()

# ccache, when present, makes rebuilds (CI reruns, several work trees) cheap; results are unchanged.
find_program(D2VR_CCACHE ccache)
if(D2VR_CCACHE AND NOT CMAKE_CXX_COMPILER_LAUNCHER)
  set(CMAKE_CXX_COMPILER_LAUNCHER "${D2VR_CCACHE}")
  set(CMAKE_C_COMPILER_LAUNCHER "${D2VR_CCACHE}")
endif()

# Debian's python3 is the interpreter Blender embeds; never pick up a pyenv one.
set(Python3_EXECUTABLE /usr/bin/python3 CACHE FILEPATH "Python used for the module and tests")
find_package(Python3 3.11 REQUIRED COMPONENTS Interpreter Development.Module)
find_package(pybind11 CONFIG REQUIRED)
find_package(TBB REQUIRED)
find_package(glm CONFIG REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(FFTW3F REQUIRED IMPORTED_TARGET fftw3f)
find_package(OpenVDB REQUIRED)
if(D2VR_OIIO_SDK_DIR)
  include(OpenImageIOFromSdk)
else()
  find_package(OpenImageIO CONFIG REQUIRED)
  include(FixOpenImageIO)
endif()
find_package(HDF5 REQUIRED COMPONENTS C)
if(D2VR_BUILD_TESTS)
  find_package(GTest REQUIRED)
endif()

add_library(d2vr_warnings INTERFACE)
target_compile_options(d2vr_warnings INTERFACE $<$<NOT:$<COMPILE_LANGUAGE:CUDA>>:-Wall;-Wextra;-Wpedantic;-Wshadow>)
# Vectorisation of the gather loops: no FP trap semantics (GCC will not vectorise floor() +
# float->int conversions otherwise). Results are unchanged (no fast-math).
target_compile_options(d2vr_warnings INTERFACE $<$<NOT:$<COMPILE_LANGUAGE:CUDA>>:-fno-trapping-math;-fno-math-errno>)
if(D2VR_NATIVE_ARCH)
  target_compile_options(d2vr_warnings INTERFACE $<$<NOT:$<COMPILE_LANGUAGE:CUDA>>:-march=native>)
elseif(D2VR_PORTABLE_ARCH)
  target_compile_options(d2vr_warnings INTERFACE $<$<NOT:$<COMPILE_LANGUAGE:CUDA>>:-march=${D2VR_PORTABLE_ARCH}>)
endif()
if(D2VR_SANITIZE)
  target_compile_options(d2vr_warnings INTERFACE $<$<NOT:$<COMPILE_LANGUAGE:CUDA>>:-fsanitize=address,undefined;-fno-omit-frame-pointer;-fno-sanitize-recover=undefined>)
  target_link_options(d2vr_warnings INTERFACE -fsanitize=address,undefined)
endif()

if(D2VR_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "D2VR_FUZZ needs clang++ (libFuzzer); got ${CMAKE_CXX_COMPILER_ID}")
  endif()
  target_compile_options(d2vr_warnings INTERFACE -fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer)
  target_link_options(d2vr_warnings INTERFACE -fsanitize=address,undefined)
endif()

add_subdirectory(native)

if(D2VR_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(D2VR_FUZZ)
  add_subdirectory(tests/fuzz)
endif()
