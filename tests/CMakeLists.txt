# SPDX-License-Identifier: GPL-3.0-or-later
# ctest is the single entry; labels: native, python, blender, gpu, samples, cuda.
file(GLOB D2VR_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/native/*_test.cpp)
add_executable(d2vr_tests ${D2VR_TEST_SOURCES})
target_link_libraries(d2vr_tests PRIVATE d2vr_core d2vr_warnings GTest::gtest_main)
# White-box tests of internal loops (window_lookup_test.cpp) include native/src headers.
target_include_directories(d2vr_tests PRIVATE ${PROJECT_SOURCE_DIR}/native/src)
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

# The GPU backend's CUDA file compiles with nvcc wherever the toolkit is installed, so the pixel
# kernel (native/src/device_kernels.hpp, which the host target runs in every build) cannot drift
# from what nvcc accepts while the default build never enables CUDA (-DD2VR_CUDA=ON links and runs
# it: `make test-cuda`).
find_program(D2VR_NVCC nvcc HINTS /usr/local/cuda/bin)
if(D2VR_NVCC AND NOT D2VR_CUDA)
  add_test(NAME cuda_backend_compiles
    COMMAND ${D2VR_NVCC} -std=c++17 -arch=sm_90 -Werror all-warnings -I${PROJECT_SOURCE_DIR}/native/include
            -I${PROJECT_SOURCE_DIR}/shaders -c ${PROJECT_SOURCE_DIR}/native/src/cuda/cuda_backend.cu
            -o ${PROJECT_BINARY_DIR}/cuda_backend_check.o)
  set_tests_properties(cuda_backend_compiles PROPERTIES LABELS cuda TIMEOUT 300)
endif()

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
add_test(NAME sample_make_sample_set_xtekct
  COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/samples/make_sample_set.py --quick --beam cone --format xtekct --overwrite --out ${PROJECT_BINARY_DIR}/sample_xtekct_quick)
set_tests_properties(sample_make_sample_set_xtekct PROPERTIES LABELS samples ENVIRONMENT "${D2VR_PYTEST_ENV}")
add_test(NAME sample_render
  COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/samples/render.py --phantom ml --views 16 --detector 16 --mode iso --size 24 --quiet --out ${PROJECT_BINARY_DIR}/sample_render_quick.png --stats-json ${PROJECT_BINARY_DIR}/sample_render_quick.json)
set_tests_properties(sample_render PROPERTIES LABELS samples ENVIRONMENT "${D2VR_PYTEST_ENV}")
add_test(NAME sample_render_device
  COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/samples/render.py --phantom ml --views 16 --detector 16 --mode dvr --size 24 --device host --quiet --out ${PROJECT_BINARY_DIR}/sample_render_device_quick.png --stats-json ${PROJECT_BINARY_DIR}/sample_render_device_quick.json)
set_tests_properties(sample_render_device PROPERTIES LABELS samples ENVIRONMENT "${D2VR_PYTEST_ENV}")
add_test(NAME sample_report
  COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/samples/report.py --quick --quiet --out ${PROJECT_BINARY_DIR}/report_quick)
set_tests_properties(sample_report PROPERTIES LABELS samples ENVIRONMENT "${D2VR_PYTEST_ENV}" TIMEOUT 120)
add_test(NAME sample_preintegration
  COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/samples/preintegration.py --quick --out ${PROJECT_BINARY_DIR}/preintegration_quick)
set_tests_properties(sample_preintegration PROPERTIES LABELS samples ENVIRONMENT "${D2VR_PYTEST_ENV}")
add_test(NAME sample_render_slabs
  COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/samples/render.py --phantom ml --views 16 --detector 16 --mode dvr --size 24 --slabs 3 --quiet --out ${PROJECT_BINARY_DIR}/sample_render_slabs_quick.png --stats-json ${PROJECT_BINARY_DIR}/sample_render_slabs_quick.json)
set_tests_properties(sample_render_slabs PROPERTIES LABELS samples ENVIRONMENT "${D2VR_PYTEST_ENV}" TIMEOUT 120)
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

# The self-contained wheel (`make addon` builds it): nothing outside it and the manylinux policy is
# needed or loaded, and the Python suite passes against it in a clean venv (NumPy 2).
add_test(NAME wheel_self_contained
  COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/wheel/run_wheel_tests.py
          --wheel-dir ${PROJECT_BINARY_DIR}/wheel/dist --venv ${PROJECT_BINARY_DIR}/wheel/test-venv
          --source ${PROJECT_SOURCE_DIR} --oiio-wheel ${PROJECT_BINARY_DIR}/wheel/downloads)
set_tests_properties(wheel_self_contained PROPERTIES LABELS wheel TIMEOUT 900 FIXTURES_REQUIRED d2vr_zip)

# The release zip (`make addon`) in Blender 3.4 as a user installs it: a legacy add-on in an empty
# user folder, no build tree on any path; the add-on unpacks its wheel and renders.
add_test(NAME blender34_release_zip
  COMMAND blender -b --factory-startup --python ${CMAKE_CURRENT_SOURCE_DIR}/blender/release_zip_legacy.py
          -- ${PROJECT_BINARY_DIR}/d2vr_blender-${PROJECT_VERSION}.zip ${PROJECT_BINARY_DIR})
set_tests_properties(blender34_release_zip PROPERTIES LABELS "blender;wheel" TIMEOUT 300 FIXTURES_REQUIRED d2vr_zip
  ENVIRONMENT "BLENDER_USER_SCRIPTS=${PROJECT_BINARY_DIR}/blender34-user/scripts;BLENDER_USER_CONFIG=${PROJECT_BINARY_DIR}/blender34-user/config"
  ENVIRONMENT_MODIFICATION "PYTHONPATH=unset:")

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

# The same suite in Blender 4.5 and 5.0 as Python modules (pip's bpy, pinned in scripts/bpy_env.py;
# wheels cached in build/bpy/wheels, venvs build/bpy/venv-<series>, made once), with the add-on zip
# installed as an extension (labels blender45, blender50). The zip is packed first (fixture
# d2vr_zip); set D2VR_ADDON_ZIP in the environment to test another zip.
# With D2VR_REQUIRE_SELF_CONTAINED=ON the bpy suites fail when enabling the add-on loads a shared
# library that is neither inside the extension nor in the manylinux policy (run_bpy.check_libraries).
option(D2VR_REQUIRE_SELF_CONTAINED "Blender 4.5/5.0 tests: the installed add-on loads only bundled and policy libraries" ON)
if(D2VR_REQUIRE_SELF_CONTAINED)
  set(D2VR_BPY_TEST_ENV "D2VR_REQUIRE_SELF_CONTAINED=1")
else()
  set(D2VR_BPY_TEST_ENV "D2VR_REQUIRE_SELF_CONTAINED=0")
endif()
add_test(NAME blender_addon_zip COMMAND ${CMAKE_COMMAND} --build ${PROJECT_BINARY_DIR} --target d2vr_addon_zip)
# A cold build of the wheel (scripts/build_wheel.py) compiles the core a second time.
set_tests_properties(blender_addon_zip PROPERTIES LABELS "blender45;blender50;wheel" FIXTURES_SETUP d2vr_zip TIMEOUT 1500)
foreach(series 4.5 5.0)
  string(REPLACE "." "" tag ${series})
  add_test(NAME bpy_env_${tag}
    COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/scripts/bpy_env.py ensure ${series} --build ${PROJECT_BINARY_DIR})
  # The first run downloads ~370 MB and installs ~1 GB; later runs only compare the pins.
  set_tests_properties(bpy_env_${tag} PROPERTIES LABELS blender${tag} FIXTURES_SETUP bpy${tag} TIMEOUT 1800)
  add_test(NAME blender${tag}_addon
    COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/blender/launch.py --bpy ${series}
            --zip ${D2VR_ADDON_ZIP} --build ${PROJECT_BINARY_DIR} --timeout 600)
  set_tests_properties(blender${tag}_addon PROPERTIES LABELS blender${tag} FIXTURES_REQUIRED "d2vr_zip;bpy${tag}"
                       TIMEOUT 660 ENVIRONMENT "${D2VR_BPY_TEST_ENV}")
  # The preview-vs-CPU tests on bpy's background GPU (headless EGL, Mesa llvmpipe), started by a
  # tiny Workbench render (run_bpy.init_gpu); the Mesa shader cache is kept in the build folder.
  add_test(NAME blender${tag}_gpu_preview
    COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/blender/launch.py --bpy ${series} --gpu
            --zip ${D2VR_ADDON_ZIP} --build ${PROJECT_BINARY_DIR} --cache ${PROJECT_BINARY_DIR}/mesa_shader_cache_bpy${tag}
            --timeout 600)
  set_tests_properties(blender${tag}_gpu_preview PROPERTIES LABELS "blender${tag};gpu"
                       FIXTURES_REQUIRED "d2vr_zip;bpy${tag}" TIMEOUT 660)
endforeach()
