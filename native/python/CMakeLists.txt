# SPDX-License-Identifier: GPL-3.0-or-later
# d2vr._native: thin pybind11 binding, one bind_<area>.cpp per header area.
file(GLOB D2VR_BIND_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
pybind11_add_module(_native MODULE NO_EXTRAS ${D2VR_BIND_SOURCES})  # no LTO: links in seconds
target_link_libraries(_native PRIVATE d2vr_core d2vr_warnings)
# Inside Blender, libraries loaded before us (e.g. OpenSubdiv's libosdCPU) export their own copies of
# inline libstdc++ templates (std::shared_ptr's _M_release, ...); without -Bsymbolic our module's
# calls bind to those and crash (seen: ProjectionField destructor segfaults in blender -b).
target_link_options(_native PRIVATE -Wl,-Bsymbolic)
# The importable package lives in the build tree: build/python/d2vr/{__init__.py,...,_native*.so}.
set(D2VR_PY_OUT ${PROJECT_BINARY_DIR}/python/d2vr)
set_target_properties(_native PROPERTIES LIBRARY_OUTPUT_DIRECTORY ${D2VR_PY_OUT})
file(GLOB D2VR_PY_FILES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/d2vr/*.py)
add_custom_target(d2vr_python ALL
  COMMAND ${CMAKE_COMMAND} -E make_directory ${D2VR_PY_OUT}
  COMMAND ${CMAKE_COMMAND} -E copy_if_different ${D2VR_PY_FILES} ${D2VR_PY_OUT}
  DEPENDS ${D2VR_PY_FILES}
  COMMENT "Copying the d2vr Python package")
add_dependencies(_native d2vr_python)
# The wheel (scikit-build-core, scripts/build_wheel.py) installs the same package: d2vr/*.py + _native.
if(SKBUILD)
  install(TARGETS _native LIBRARY DESTINATION d2vr)
  install(FILES ${D2VR_PY_FILES} DESTINATION d2vr)
endif()
