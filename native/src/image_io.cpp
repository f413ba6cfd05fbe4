// SPDX-License-Identifier: GPL-3.0-or-later
// Image output through OpenImageIO, atomically (temporary file + rename).
#include <d2vr/error.hpp>
#include <d2vr/image_io.hpp>

#include <OpenImageIO/imageio.h>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <chrono>
#include <cstdint>
#include <filesystem>
#include <system_error>

namespace d2vr {

namespace {

std::string extension_of(const std::string& path) {
    std::string e = std::filesystem::path(path).extension().string();
    std::transform(e.begin(), e.end(), e.begin(), [](unsigned char c) { return char(std::tolower(c)); });
    return e;
}

OIIO::TypeDesc pixel_type(const std::string& path, const std::string& ext, int bits) {
    if (ext == ".png") {
        if (bits == 8) return OIIO::TypeDesc::UINT8;
        if (bits == 16) return OIIO::TypeDesc::UINT16;
        throw_error<InvalidArgument>("write_image: bits ", bits, " not supported for PNG '", path,
                                     "'; expected 8 or 16");
    }
    if (ext == ".exr") {
        if (bits == 32) return OIIO::TypeDesc::FLOAT;
        if (bits == 16) return OIIO::TypeDesc::HALF;
        throw_error<InvalidArgument>("write_image: bits ", bits, " not supported for EXR '", path,
                                     "'; expected 16 (half) or 32 (float)");
    }
    if (ext == ".tif" || ext == ".tiff") {
        if (bits == 8) return OIIO::TypeDesc::UINT8;
        if (bits == 16) return OIIO::TypeDesc::UINT16;
        if (bits == 32) return OIIO::TypeDesc::FLOAT;
        throw_error<InvalidArgument>("write_image: bits ", bits, " not supported for TIFF '", path,
                                     "'; expected 8, 16 or 32");
    }
    throw_error<InvalidArgument>("write_image: unsupported extension '", ext, "' of '", path,
                                 "'; expected one of .png, .exr, .tif, .tiff");
}

std::string temporary_name(const std::filesystem::path& target) {
    static std::atomic<unsigned> counter{0};
    const auto stamp = std::chrono::steady_clock::now().time_since_epoch().count();
    // Appended piece by piece: GCC 12 warns falsely (-Wrestrict) on "." + std::string&&.
    std::string name(1, '.');
    name += target.stem().string();
    name += ".d2vr-tmp-";
    name += std::to_string(stamp);
    name += '-';
    name += std::to_string(counter.fetch_add(1));
    name += target.extension().string();
    return (target.parent_path() / name).string();
}

}  // namespace

void write_image(const std::string& path, const float* pixels, std::size_t width, std::size_t height,
                 std::size_t channels, int bits) {
    if (width == 0 || height == 0)
        throw_error<ShapeError>("write_image: image of '", path, "' is empty; expected width, height >= 1, got ",
                                width, " x ", height);
    if (channels < 1 || channels > 4)
        throw_error<ShapeError>("write_image: channels must be 1..4 for '", path, "'; got ", channels);
    if (!pixels) throw_error<InvalidArgument>("write_image: pixels is null for '", path, "'");
    const std::string ext = extension_of(path);
    const OIIO::TypeDesc type = pixel_type(path, ext, bits);
    const std::filesystem::path target(path);
    std::error_code ec;
    const std::filesystem::path dir = target.has_parent_path() ? target.parent_path() : std::filesystem::path(".");
    if (!std::filesystem::is_directory(dir, ec))
        throw_error<IoError>("write_image: directory of '", path, "' does not exist; expected an existing folder, got '",
                             dir.string(), "'");
    const std::string tmp = temporary_name(target);
    auto out = OIIO::ImageOutput::create(tmp);
    if (!out)
        throw_error<IoError>("write_image: cannot create a writer for '", path, "': ", OIIO::geterror());
    OIIO::ImageSpec spec(int(width), int(height), int(channels), type);
    if (channels == 4) spec.alpha_channel = 3;
    if (channels == 2) spec.alpha_channel = 1;
    if (ext == ".exr") spec.attribute("compression", "zip");
    if (!out->open(tmp, spec))
        throw_error<IoError>("write_image: cannot open '", path, "' for writing: ", out->geterror());
    // OIIO converts float to the file's type with clamping and rounding for integer types.
    const bool ok = out->write_image(OIIO::TypeDesc::FLOAT, pixels);
    const std::string err = ok ? std::string() : out->geterror();
    const bool closed = out->close();
    if (!ok || !closed) {
        std::filesystem::remove(tmp, ec);
        throw_error<IoError>("write_image: writing '", path, "' failed: ", ok ? out->geterror() : err);
    }
    std::filesystem::rename(tmp, target, ec);
    if (ec) {
        std::error_code ec2;
        std::filesystem::remove(tmp, ec2);
        throw_error<IoError>("write_image: cannot move the finished image to '", path, "': ", ec.message());
    }
}

FloatImage read_image(const std::string& path, bool normalize) {
    // Stored values by default, as the projection loader reads them (counts stay counts: a
    // uint16 pixel of 40000 reads 40000.0); normalize = true gives OpenImageIO's [0, 1] scaling
    // of integer types (the inverse of write_image's quantisation). Floats are read as they are.
    std::error_code ec;
    const auto st = std::filesystem::status(path, ec);
    if (st.type() != std::filesystem::file_type::regular)
        throw_error<IoError>("read_image: '", path, "' ",
                             st.type() == std::filesystem::file_type::not_found ? "does not exist" : "is not a regular file",
                             "; expected an image file");
    auto in = OIIO::ImageInput::open(path);
    if (!in) throw_error<IoError>("read_image: cannot open '", path, "': ", OIIO::geterror());
    const OIIO::ImageSpec& spec = in->spec();
    FloatImage img;
    img.width = std::size_t(spec.width);
    img.height = std::size_t(spec.height);
    img.channels = std::size_t(spec.nchannels);
    img.pixels.resize(img.width * img.height * img.channels);
    const int nc = spec.nchannels;
    auto read_stored = [&](auto tag, OIIO::TypeDesc type) {
        std::vector<decltype(tag)> tmp(img.pixels.size());
        const bool ok = in->read_image(0, 0, 0, nc, type, tmp.data());
        std::transform(tmp.begin(), tmp.end(), img.pixels.begin(), [](auto v) { return static_cast<float>(v); });
        return ok;
    };
    bool ok = false;
    switch (normalize ? int(OIIO::TypeDesc::FLOAT) : int(spec.format.basetype)) {
        case OIIO::TypeDesc::UINT8: ok = read_stored(std::uint8_t{}, OIIO::TypeDesc::UINT8); break;
        case OIIO::TypeDesc::INT8: ok = read_stored(std::int8_t{}, OIIO::TypeDesc::INT8); break;
        case OIIO::TypeDesc::UINT16: ok = read_stored(std::uint16_t{}, OIIO::TypeDesc::UINT16); break;
        case OIIO::TypeDesc::INT16: ok = read_stored(std::int16_t{}, OIIO::TypeDesc::INT16); break;
        case OIIO::TypeDesc::UINT32: ok = read_stored(std::uint32_t{}, OIIO::TypeDesc::UINT32); break;
        case OIIO::TypeDesc::INT32: ok = read_stored(std::int32_t{}, OIIO::TypeDesc::INT32); break;
        default: ok = in->read_image(0, 0, 0, nc, OIIO::TypeDesc::FLOAT, img.pixels.data()); break;
    }
    // A truncated file can read "successfully" with the error state set.
    if (!ok || in->has_error())
        throw_error<IoError>("read_image: reading '", path, "' failed (truncated or corrupt?): ", in->geterror());
    in->close();
    return img;
}

}  // namespace d2vr
