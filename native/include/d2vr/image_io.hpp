// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// Writing and reading rendered images with OpenImageIO. Data are float RGBA (or 1-4 channels),
// rows top-down, premultiplied (associated) alpha as render() makes them.
//  - PNG 8 or 16 bit: values clamped to [0, 1] and quantised (round to nearest); no transfer
//    curve is applied (the float values are written as they are, which viewers read as sRGB).
//    PNG stores straight alpha: OpenImageIO un-premultiplies on write and premultiplies on read.
//  - EXR: 32-bit float (bits = 32) or half (bits = 16), associated alpha, linear, no clamping.
//  - TIFF: 8, 16 or 32 (float) bits.
// Files are written durably (atomic_file.hpp): to a temporary in the same folder with every write
// checked, fsync'd and renamed into place, so a reader never sees a half-written image and a
// failed write (full disk, file-size limit) throws IoError naming the path and the OS reason,
// leaving an existing file unchanged.
#include <cstddef>
#include <string>
#include <vector>

namespace d2vr {

/// A float image as read back: height x width x channels, rows top-down.
struct FloatImage {
    std::size_t width = 0, height = 0, channels = 0;
    std::vector<float> pixels;
};

/// The bit depth write_image uses for `path`: `bits`, checked against what the extension's format
/// stores (throws InvalidArgument naming both), or the format's default when bits = 0 (8 for
/// PNG/TIFF, 32 for EXR). Lets a caller refuse an output before doing any work.
int image_bits(const std::string& path, int bits = 0);

/// Writes `pixels` (height * width * channels floats) to `path`; the format comes from the
/// extension (.png, .exr, .tif/.tiff). bits: 8/16 for PNG, 16/32 for EXR, 8/16/32 for TIFF.
void write_image(const std::string& path, const float* pixels, std::size_t width, std::size_t height,
                 std::size_t channels = 4, int bits = 8);
/// Reads an image as float: the stored values (an 8/16-bit pixel keeps its integer value, e.g.
/// 40000.0, as projection counts are read), or with `normalize` integer types scaled to [0, 1]
/// (undoing write_image's quantisation). Float images (EXR, float TIFF) read exactly as stored.
FloatImage read_image(const std::string& path, bool normalize = false);

}  // namespace d2vr
