# SPDX-License-Identifier: GPL-3.0-or-later
# OpenImageIO for the self-contained wheel: the OIIO project's own libOpenImageIO (from the index's
# `openimageio` wheel: image libraries linked in, needs only zlib) with the same release's headers,
# prepared by scripts/oiio_sdk.py in D2VR_OIIO_SDK_DIR. Defines the targets find_package(OpenImageIO)
# would, so the rest of the build does not know which OpenImageIO it links.
include(${D2VR_OIIO_SDK_DIR}/sdk.cmake)
foreach(_pair "OpenImageIO_Util;${D2VR_OIIO_SDK_UTIL_LIB}" "OpenImageIO;${D2VR_OIIO_SDK_LIB}")
  list(GET _pair 0 _name)
  list(GET _pair 1 _lib)
  add_library(OpenImageIO::${_name} SHARED IMPORTED)
  get_filename_component(_soname ${_lib} NAME)
  set_target_properties(OpenImageIO::${_name} PROPERTIES
    IMPORTED_LOCATION ${D2VR_OIIO_SDK_DIR}/${_lib}
    IMPORTED_SONAME ${_soname}
    INTERFACE_INCLUDE_DIRECTORIES ${D2VR_OIIO_SDK_DIR}/include)
endforeach()
# OIIO's headers include Imath's inline types (<Imath/...> in /usr/include: Debian's libimath-dev,
# the 3.1 series the wheel was built with); nothing links libImath.
target_link_libraries(OpenImageIO::OpenImageIO INTERFACE OpenImageIO::OpenImageIO_Util)
message(STATUS "OpenImageIO ${D2VR_OIIO_SDK_VERSION} from ${D2VR_OIIO_SDK_DIR}")
