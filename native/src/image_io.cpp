// SPDX-License-Identifier: GPL-3.0-or-later
// Image output through OpenImageIO, durably (atomic_file.hpp): encoded through an IOProxy into a
// temporary beside the target with checked writes, fsync'd and renamed into place.
#include "oiio_output.hpp"

#include <d2vr/atomic_file.hpp>
#include <d2vr/error.hpp>
#include <d2vr/image_io.hpp>

#include <OpenImageIO/filesystem.h>
#include <OpenImageIO/imageio.h>

#include <algorithm>
#include <cctype>
#include <cstdint>
#include <filesystem>
#include <mutex>
#include <vector>

namespace d2vr {

namespace {

std::string extension_of(const std::string& path) {
    std::string e = std::filesystem::path(path).extension().string();
    std::transform(e.begin(), e.end(), e.begin(), [](unsigned char c) { return char(std::tolower(c)); });
    return e;
}

OIIO::TypeDesc pixel_type(const std::string& path, const std::string& ext, int bits) {
    if (bits == 0) bits = ext == ".exr" ? 32 : 8;  // the formats' defaults (image_bits)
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

}  // namespace

}  // namespace d2vr

namespace d2vr::detail {

namespace {

/// OpenImageIO's I/O through an OutputFile: every write is a checked pwrite, and the first
/// failure is kept (writers that ignore a short write, as PNG's does, cannot hide it). Reads are
/// served too: libtiff reads its previous directory back when it appends a page.
class OutputFileProxy final : public OIIO::Filesystem::IOProxy {
public:
    explicit OutputFileProxy(OutputFile& file) : IOProxy(file.path().string(), Write), m_file(file) {}
    const char* proxytype() const override { return "d2vr-output-file"; }
    bool seek(int64_t offset) override {
        if (offset < 0) return false;
        m_pos = offset;
        return true;
    }
    size_t write(const void* buf, size_t size) override {
        const size_t n = pwrite(buf, size, m_pos);
        m_pos += static_cast<int64_t>(n);
        return n;
    }
    size_t pwrite(const void* buf, size_t size, int64_t offset) override {
        if (offset < 0) return 0;
        int err = 0;
        const size_t n = m_file.try_pwrite(buf, size, static_cast<std::uint64_t>(offset), err);
        std::lock_guard<std::mutex> lock(m_mutex);
        m_size = std::max<std::uint64_t>(m_size, static_cast<std::uint64_t>(offset) + n);
        if (err && !m_errno) m_errno = err;
        return n;
    }
    size_t read(void* buf, size_t size) override {
        const size_t n = pread(buf, size, m_pos);
        m_pos += static_cast<int64_t>(n);
        return n;
    }
    size_t pread(void* buf, size_t size, int64_t offset) override {
        return offset < 0 ? 0 : m_file.try_pread(buf, size, static_cast<std::uint64_t>(offset));
    }
    size_t size() const override {
        std::lock_guard<std::mutex> lock(m_mutex);
        return static_cast<size_t>(m_size);
    }
    /// The errno of the first failed write (0: none).
    int first_errno() const {
        std::lock_guard<std::mutex> lock(m_mutex);
        return m_errno;
    }

private:
    OutputFile& m_file;
    mutable std::mutex m_mutex;
    std::uint64_t m_size = 0;
    int m_errno = 0;
};

/// OpenImageIO's messages, which may hold several lines, as one line.
std::string one_line(std::string text) {
    while (!text.empty() && (text.back() == '\n' || text.back() == ' ')) text.pop_back();
    for (std::size_t at = text.find('\n'); at != std::string::npos; at = text.find('\n', at)) text.replace(at, 1, "; ");
    return text;
}

/// open + write_image per subimage + close; false on OpenImageIO's first reported failure.
bool write_subimages(OIIO::ImageOutput& out, const std::string& name, const OIIO::ImageSpec& spec,
                     const float* const* pixels, std::size_t count) {
    bool ok = true;
    if (count == 1) {
        ok = out.open(name, spec);
    } else {
        std::vector<OIIO::ImageSpec> specs(count, spec);
        ok = out.open(name, static_cast<int>(count), specs.data());
    }
    for (std::size_t i = 0; ok && i < count; ++i) {
        if (i > 0) ok = out.open(name, spec, OIIO::ImageOutput::AppendSubimage);
        // OIIO converts float to the file's type with clamping and rounding for integer types.
        ok = ok && out.write_image(OIIO::TypeDesc::FLOAT, pixels[i]);
    }
    return out.close() && ok;
}

/// Whether every subimage of the file reads back whole (for writers used without a proxy).
bool reads_back_whole(const std::string& name, std::size_t count, const OIIO::ImageSpec& spec) {
    auto in = OIIO::ImageInput::open(name);
    if (!in) {
        (void)OIIO::geterror();
        return false;
    }
    std::vector<float> buf(static_cast<std::size_t>(spec.width) * static_cast<std::size_t>(spec.height) *
                           static_cast<std::size_t>(spec.nchannels));
    bool ok = true;
    for (std::size_t i = 0; ok && i < count; ++i)
        ok = in->seek_subimage(static_cast<int>(i), 0) &&
             in->read_image(static_cast<int>(i), 0, 0, spec.nchannels, OIIO::TypeDesc::FLOAT, buf.data()) &&
             !in->has_error();
    (void)in->geterror();
    in->close();
    return ok;
}

}  // namespace

void write_oiio_images(OutputFile& file, const std::string& format_path, const OIIO::ImageSpec& spec,
                       const float* const* pixels, std::size_t count) {
    OutputFileProxy proxy(file);  // outlives `out`, whose destructor may still close through it
    auto out = OIIO::ImageOutput::create(format_path);
    if (!out)
        throw_error<IoError>(file.where(), ": no image writer for '", file.shown().string(), "': ",
                             one_line(OIIO::geterror()));
    if (count > 1 && !out->supports("multiimage"))
        throw_error<IoError>(file.where(), ": '", file.shown().string(), "' is not a multi-image format; expected .tif");
    const std::string name = file.path().string();
    // OpenImageIO 2.4 with this libtiff fails to write the (empty) Exif directory of every TIFF and
    // says so only in geterror(), with close() true: D2VR writes no Exif, so none is asked for.
    OIIO::ImageSpec file_spec = spec;
    const bool tiff = std::string(out->format_name()) == "tiff";
    if (tiff) file_spec.attribute("tiff:write_exif", 0);
    // Through an IOProxy its TIFF writer also loses every page after the first (the directories
    // are not linked), so TIFF goes by name: libtiff checks its own writes, and the file is read
    // back whole before it counts as written.
    const bool by_proxy = out->supports("ioproxy") && !tiff;
    if (by_proxy && out->set_ioproxy(&proxy)) {
        const bool ok = write_subimages(*out, name, file_spec, pixels, count);
        const std::string err = one_line(out->geterror());
        // The OS reason first: an OpenImageIO message after a failed write is only its echo.
        if (proxy.first_errno()) file.fail(proxy.first_errno(), "write");
        // A message with a true result is a failure too (a writer that reports and goes on).
        if (!ok || !err.empty())
            throw_error<IoError>(file.where(), ": writing '", file.shown().string(), "' failed: ", err);
        return;
    }
    // By name: OpenImageIO opens the temporary itself (the same inode), and only reading it all
    // back shows whether every byte arrived.
    const bool ok = write_subimages(*out, name, file_spec, pixels, count);
    const std::string err = one_line(out->geterror());
    if (!ok || !err.empty() || !reads_back_whole(name, count, file_spec)) {
        if (const int e = file.probe_write_errno()) file.fail(e, "write");
        throw_error<IoError>(file.where(), ": writing '", file.shown().string(), "' failed: ",
                             err.empty() ? std::string("it does not read back whole") : err);
    }
}

}  // namespace d2vr::detail

namespace d2vr {

int image_bits(const std::string& path, int bits) {
    const std::string ext = extension_of(path);
    const OIIO::TypeDesc type = pixel_type(path, ext, bits);
    return type == OIIO::TypeDesc::UINT8 ? 8 : type == OIIO::TypeDesc::UINT16 || type == OIIO::TypeDesc::HALF ? 16 : 32;
}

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
    OIIO::ImageSpec spec(int(width), int(height), int(channels), type);
    if (channels == 4) spec.alpha_channel = 3;
    if (channels == 2) spec.alpha_channel = 1;
    if (ext == ".exr") spec.attribute("compression", "zip");
    detail::AtomicFile file(path, "write_image");
    const float* const images[1] = {pixels};
    detail::write_oiio_images(file.file(), path, spec, images, 1);
    file.commit();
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
