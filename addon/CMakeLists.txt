# SPDX-License-Identifier: GPL-3.0-or-later
# The Blender add-on, staged in the build tree as build/addon/d2vr_blender/ (sources, shaders and
# the built d2vr package with its native module), and packed by the d2vr_addon_zip target.
# Included from tests/CMakeLists.txt, which registers its Blender tests.
set(D2VR_ADDON_STAGED ${PROJECT_BINARY_DIR}/addon/d2vr_blender)
set(D2VR_ADDON_ZIP ${PROJECT_BINARY_DIR}/d2vr_blender-${PROJECT_VERSION}.zip)
set(D2VR_ADDON_ZIP ${D2VR_ADDON_ZIP} PARENT_SCOPE)  # the Blender 4.5/5.0 tests install this zip
file(GLOB_RECURSE D2VR_ADDON_SOURCES CONFIGURE_DEPENDS
  ${PROJECT_SOURCE_DIR}/addon/*.py ${PROJECT_SOURCE_DIR}/addon/*.toml ${PROJECT_SOURCE_DIR}/shaders/*.glsl)
file(GLOB D2VR_ADDON_PY_PACKAGE CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/native/python/d2vr/*.py)
add_custom_command(
  OUTPUT ${PROJECT_BINARY_DIR}/addon/staged.stamp
  COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/scripts/addon_package.py stage ${D2VR_ADDON_STAGED}
          --python-package ${PROJECT_BINARY_DIR}/python/d2vr
  COMMAND ${CMAKE_COMMAND} -E touch ${PROJECT_BINARY_DIR}/addon/staged.stamp
  DEPENDS ${D2VR_ADDON_SOURCES} ${D2VR_ADDON_PY_PACKAGE} _native ${PROJECT_SOURCE_DIR}/scripts/addon_package.py
  COMMENT "Staging the Blender add-on in ${D2VR_ADDON_STAGED}")
add_custom_target(d2vr_addon ALL DEPENDS ${PROJECT_BINARY_DIR}/addon/staged.stamp)
add_dependencies(d2vr_addon _native d2vr_python)
# The release zip carries the self-contained wheel (scripts/build_wheel.py: its own CMake build in
# build/wheel/cmake with portable flags and OpenImageIO from the index, repaired by auditwheel),
# not the build tree's module, which needs this machine's libraries.
set(D2VR_WHEEL_DIST ${PROJECT_BINARY_DIR}/wheel/dist)
add_custom_target(d2vr_wheel
  COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/scripts/build_wheel.py --build ${PROJECT_BINARY_DIR}
  COMMENT "Building the self-contained d2vr wheel in ${PROJECT_BINARY_DIR}/wheel"
  USES_TERMINAL)
add_custom_target(d2vr_addon_zip
  COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/scripts/addon_package.py zip ${D2VR_ADDON_ZIP}
          --staged ${D2VR_ADDON_STAGED} --wheel ${D2VR_WHEEL_DIST}
  DEPENDS d2vr_addon d2vr_wheel
  COMMENT "Packing ${D2VR_ADDON_ZIP}")
