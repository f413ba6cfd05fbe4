# SPDX-License-Identifier: GPL-3.0-or-later
# Benchmarks are not tests: built here, run by `make bench`, never by ctest.
find_package(benchmark REQUIRED)
file(GLOB D2VR_BENCH_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_bench.cpp)
foreach(src ${D2VR_BENCH_SOURCES})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  target_link_libraries(${name} PRIVATE d2vr_core d2vr_warnings benchmark::benchmark)
endforeach()
