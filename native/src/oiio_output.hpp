// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// Internal: float images through OpenImageIO into a durable OutputFile (atomic_file.hpp), shared by
// write_image and the projection-set writers. OpenImageIO's PNG writer does not report a failed
// write, so the bytes never go through OpenImageIO's own file: an IOProxy writes them into the
// OutputFile with checked POSIX calls and keeps the first OS error (no copy of the encoded file in
// memory, which matters for a multi-page TIFF of a whole scan). A format without proxy support
// would be written by name and read back whole; every format D2VR writes (PNG, EXR, TIFF) has it.
#include <d2vr/atomic_file.hpp>

#include <OpenImageIO/imageio.h>

#include <cstddef>
#include <string>

namespace d2vr::detail {

/// Writes `count` subimages of `spec` (pixels[i]: float, spec's size) into `file`, in the format
/// of `format_path`'s extension. count > 1 needs a multi-image format (TIFF). Throws IoError with
/// the OS reason of the first failed write, or OpenImageIO's message.
void write_oiio_images(OutputFile& file, const std::string& format_path, const OIIO::ImageSpec& spec,
                       const float* const* pixels, std::size_t count);

}  // namespace d2vr::detail
