# SPDX-License-Identifier: GPL-3.0-or-later
# ctest is the single entry; labels: native, python, blender, gpu, samples.
file(GLOB D2VR_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/native/*_test.cpp)
add_executable(d2vr_tests ${D2VR_TEST_SOURCES})
target_link_libraries(d2vr_tests PRIVATE d2vr_core d2vr_warnings GTest::gtest_main)
target_compile_definitions(d2vr_tests PRIVATE D2VR_SHARED_DATA="${PROJECT_SOURCE_DIR}/../shared/data")
# One ctest per test suite (TEST(Suite, Case) -> native.Suite): the binary links OpenVDB,
# OpenImageIO and HDF5, whose dynamic loading costs ~1 s per process, so a process per case
# would spend most of the suite's time in the loader.
set(D2VR_TEST_SUITES "")
foreach(src ${D2VR_TEST_SOURCES})
  file(STRINGS ${src} _lines REGEX "^TEST(_F|_P)?\\([A-Za-z0-9_]+,")
  foreach(line ${_lines})
    string(REGEX REPLACE "^TEST(_F|_P)?\\(([A-Za-z0-9_]+),.*" "\\2" suite "${line}")
    list(APPEND D2VR_TEST_SUITES ${suite})
  endforeach()
endforeach()
list(REMOVE_DUPLICATES D2VR_TEST_SUITES)
foreach(suite ${D2VR_TEST_SUITES})
  add_test(NAME native.${suite} COMMAND d2vr_tests --gtest_filter=${suite}.*:*/${suite}.*)
  set_tests_properties(native.${suite} PROPERTIES LABELS native)
endforeach()

set(D2VR_PYTEST_ENV "PYTHONPATH=${PROJECT_BINARY_DIR}/python;D2VR_SOURCE_DIR=${PROJECT_SOURCE_DIR}")
add_test(NAME pytest_bindings
  COMMAND ${Python3_EXECUTABLE} -m pytest -q -p no:cacheprovider ${CMAKE_CURRENT_SOURCE_DIR}/python)
set_tests_properties(pytest_bindings PROPERTIES LABELS python ENVIRONMENT "${D2VR_PYTEST_ENV}")

# Each sample script a user runs, run from an explicit list in a quick mode.
add_test(NAME sample_table1
  COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/samples/table1.py --quick --json ${PROJECT_BINARY_DIR}/table1_quick.json)
set_tests_properties(sample_table1 PROPERTIES LABELS samples ENVIRONMENT "${D2VR_PYTEST_ENV}")
add_test(NAME sample_cranium
  COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/samples/cranium.py --quick --quiet --out ${PROJECT_BINARY_DIR}/cranium_quick)
set_tests_properties(sample_cranium PROPERTIES LABELS samples ENVIRONMENT "${D2VR_PYTEST_ENV}" SKIP_RETURN_CODE 77)

add_test(NAME sample_make_sample_set
  COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/samples/make_sample_set.py --quick --model counts --cor-offset 2.5 --overwrite --out ${PROJECT_BINARY_DIR}/sample_scan_quick)
set_tests_properties(sample_make_sample_set PROPERTIES LABELS samples ENVIRONMENT "${D2VR_PYTEST_ENV}")
add_test(NAME sample_render
  COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/samples/render.py --phantom ml --views 16 --detector 16 --mode iso --size 24 --quiet --out ${PROJECT_BINARY_DIR}/sample_render_quick.png --stats-json ${PROJECT_BINARY_DIR}/sample_render_quick.json)
set_tests_properties(sample_render PROPERTIES LABELS samples ENVIRONMENT "${D2VR_PYTEST_ENV}")
add_test(NAME sample_report
  COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/samples/report.py --quick --quiet --out ${PROJECT_BINARY_DIR}/report_quick)
set_tests_properties(sample_report PROPERTIES LABELS samples ENVIRONMENT "${D2VR_PYTEST_ENV}" TIMEOUT 120)
add_test(NAME sample_preintegration
  COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/samples/preintegration.py --quick --out ${PROJECT_BINARY_DIR}/preintegration_quick)
set_tests_properties(sample_preintegration PROPERTIES LABELS samples ENVIRONMENT "${D2VR_PYTEST_ENV}")
add_test(NAME sample_render_grid_dvr
  COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/samples/render.py --phantom shepp-logan --views 16 --detector 16 --field grid --grid 16 --mode dvr --size 24 --quiet --out ${PROJECT_BINARY_DIR}/sample_render_grid_quick.exr)
set_tests_properties(sample_render_grid_dvr PROPERTIES LABELS samples ENVIRONMENT "${D2VR_PYTEST_ENV}")

# Inside Blender: a .vdb from export_vdb imports as a Volume object exactly over its box.
add_test(NAME blender_vdb_import
  COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/blender/run_vdb_import.py)
set_tests_properties(blender_vdb_import PROPERTIES LABELS blender ENVIRONMENT "${D2VR_PYTEST_ENV}" SKIP_RETURN_CODE 77 TIMEOUT 180)

if(D2VR_BUILD_BENCH)
  add_subdirectory(bench)
endif()

# The Blender add-on (staged into build/addon/d2vr_blender) and its tests: pytest inside
# `blender -b --factory-startup` (label blender) and the GPU preview under xvfb-run (label gpu).
add_subdirectory(${PROJECT_SOURCE_DIR}/addon ${PROJECT_BINARY_DIR}/addon)
add_test(NAME blender_addon
  COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/blender/launch.py --addon ${PROJECT_BINARY_DIR}/addon/d2vr_blender)
set_tests_properties(blender_addon PROPERTIES LABELS blender SKIP_RETURN_CODE 77 TIMEOUT 300)
add_test(NAME blender_gpu_preview
  COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/blender/launch.py --gpu --addon ${PROJECT_BINARY_DIR}/addon/d2vr_blender
          --cache ${PROJECT_BINARY_DIR}/mesa_shader_cache)
set_tests_properties(blender_gpu_preview PROPERTIES LABELS "blender;gpu" SKIP_RETURN_CODE 77 TIMEOUT 300 RUN_SERIAL ON)
# The add-on's first minutes in a window (Xvfb): import, modes, jobs, responsiveness, screenshots
# into out/screenshots/ (the README's). Under label gpu only: it takes minutes on software OpenGL.
add_test(NAME blender_gui_first_minutes
  COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/blender/launch.py --gpu --blender-arg=--enable-event-simulate
          --addon ${PROJECT_BINARY_DIR}/addon/d2vr_blender --cache ${PROJECT_BINARY_DIR}/mesa_shader_cache
          --script ${CMAKE_CURRENT_SOURCE_DIR}/blender/gui_first_minutes.py -- --out ${PROJECT_SOURCE_DIR}/out/screenshots)
set_tests_properties(blender_gui_first_minutes PROPERTIES LABELS gpu SKIP_RETURN_CODE 77 TIMEOUT 600 RUN_SERIAL ON)
add_test(NAME sample_blender_render
  COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/blender/launch.py --addon ${PROJECT_BINARY_DIR}/addon/d2vr_blender
          --script ${PROJECT_SOURCE_DIR}/samples/blender_render.py --
          --phantom ml --views 16 --detector 16 --mode iso --size 24 --out ${PROJECT_BINARY_DIR}/sample_blender_render.png
          --stats-json ${PROJECT_BINARY_DIR}/sample_blender_render.json)
set_tests_properties(sample_blender_render PROPERTIES LABELS "samples;blender" SKIP_RETURN_CODE 77 TIMEOUT 120)
add_test(NAME sample_blender_demo
  COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/blender/launch.py --addon ${PROJECT_BINARY_DIR}/addon/d2vr_blender
          --script ${PROJECT_SOURCE_DIR}/samples/blender_demo.py -- --quick --out ${PROJECT_BINARY_DIR}/blender_demo_quick)
set_tests_properties(sample_blender_demo PROPERTIES LABELS "samples;blender" SKIP_RETURN_CODE 77 TIMEOUT 300)
