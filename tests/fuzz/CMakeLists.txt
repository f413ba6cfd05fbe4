# SPDX-License-Identifier: GPL-3.0-or-later
# libFuzzer targets (clang only; `make fuzz` configures build-fuzz with clang++ and D2VR_FUZZ=ON).
# Each runs for a fixed budget from its seed corpus; not part of ctest or `make test`.
foreach(name manifest_fuzz frame_reader_fuzz)
  add_executable(${name} ${name}.cpp)
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR}/native/src)
  target_link_libraries(${name} PRIVATE d2vr_core d2vr_warnings)
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
endforeach()
