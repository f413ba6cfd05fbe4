// SPDX-License-Identifier: GPL-3.0-or-later
// Frame stacks from images (OpenImageIO), raw binary and HDF5 (C library), and their writers.
#include "frame_source.hpp"
#include "oiio_output.hpp"

#include <d2vr/atomic_file.hpp>
#include <d2vr/error.hpp>
#include <d2vr/file_checks.hpp>

#include <OpenImageIO/imageio.h>
#include <hdf5.h>

#include <algorithm>
#include <bit>
#include <cstring>
#include <fstream>
#include <limits>
#include <mutex>
#include <type_traits>

namespace d2vr::detail {

namespace fs = std::filesystem;

namespace {

std::string quoted(const fs::path& p) { return "'" + p.string() + "'"; }

/// Throws IoError unless `file` exists and is a regular file (detail::require_regular_file says
/// what else it is; checked before any open: opening a FIFO would block forever).
void require_regular(const fs::path& file, const std::string& where, const std::string& field, const char* expected) {
    std::error_code ec;
    if (!fs::exists(file, ec) && !ec)
        throw_error<IoError>(where, ": ", field, " file ", quoted(file), " does not exist; expected ", expected);
    require_regular_file(file, where, field + " file");
}

// ---------------------------------------------------------------- OpenImageIO

std::string oiio_type_name(OIIO::TypeDesc t) {
    switch (t.basetype) {
        case OIIO::TypeDesc::UINT8: return "uint8";
        case OIIO::TypeDesc::INT8: return "int8";
        case OIIO::TypeDesc::UINT16: return "uint16";
        case OIIO::TypeDesc::INT16: return "int16";
        case OIIO::TypeDesc::UINT32: return "uint32";
        case OIIO::TypeDesc::INT32: return "int32";
        case OIIO::TypeDesc::HALF: return "float16";
        case OIIO::TypeDesc::FLOAT: return "float32";
        case OIIO::TypeDesc::DOUBLE: return "float64";
        default: return t.c_str();
    }
}

bool oiio_type_supported(OIIO::TypeDesc t) {
    switch (t.basetype) {
        case OIIO::TypeDesc::UINT8:
        case OIIO::TypeDesc::INT8:
        case OIIO::TypeDesc::UINT16:
        case OIIO::TypeDesc::INT16:
        case OIIO::TypeDesc::UINT32:
        case OIIO::TypeDesc::INT32:
        case OIIO::TypeDesc::HALF:
        case OIIO::TypeDesc::FLOAT:
        case OIIO::TypeDesc::DOUBLE: return true;
        default: return false;
    }
}

/// OpenImageIO's pending error text (the reader's and the global one), on one line and short:
/// a message never carries a whole multi-line dump.
std::string oiio_error(const OIIO::ImageInput* in) {
    std::string err = in ? in->geterror() : std::string();
    const std::string global = OIIO::geterror();
    if (!global.empty()) err += (err.empty() ? "" : "; ") + global;
    std::replace(err.begin(), err.end(), '\n', ' ');
    constexpr std::size_t kMax = 300;
    if (err.size() > kMax) err = err.substr(0, kMax) + "...";
    return err.empty() ? std::string("no detail from OpenImageIO") : err;
}

// The whole image, or its scanlines [y0, y1) of the data window (y0 >= 0: a z-slab's rows).
bool read_pixels(OIIO::ImageInput& in, int subimage, OIIO::TypeDesc t, void* data, int y0, int y1) {
    if (y0 < 0) return in.read_image(subimage, 0, 0, 1, t, data);
    if (!in.seek_subimage(subimage, 0)) return false;
    const int y = in.spec().y;
    return in.read_scanlines(subimage, 0, y + y0, y + y1, 0, 0, 1, t, data);
}

template <class T>
bool read_as(OIIO::ImageInput& in, int subimage, OIIO::TypeDesc t, std::size_t n, float* out, int y0, int y1) {
    std::vector<T> tmp(n);
    if (!read_pixels(in, subimage, t, tmp.data(), y0, y1)) return false;
    std::transform(tmp.begin(), tmp.end(), out, [](T v) { return static_cast<float>(v); });
    return true;
}

/// Reads channel 0 of a subimage as float, keeping integer values as they are (no normalising).
/// A read counts as good only if OpenImageIO also has no pending error: a truncated TIFF's
/// missing strip makes read_image return true with has_error() set (and zeros in the pixels).
/// Rows [y0, y1) only where y0 >= 0 (scanline images: TIFF strips, PNG; n = their pixels).
bool read_values(OIIO::ImageInput& in, int subimage, OIIO::TypeDesc format, std::size_t n, float* out, int y0 = -1,
                 int y1 = -1) {
    (void)in.geterror();  // nothing stale from an earlier call counts against this read
    bool ok = false;
    switch (format.basetype) {
        case OIIO::TypeDesc::UINT8: ok = read_as<std::uint8_t>(in, subimage, OIIO::TypeDesc::UINT8, n, out, y0, y1); break;
        case OIIO::TypeDesc::INT8: ok = read_as<std::int8_t>(in, subimage, OIIO::TypeDesc::INT8, n, out, y0, y1); break;
        case OIIO::TypeDesc::UINT16: ok = read_as<std::uint16_t>(in, subimage, OIIO::TypeDesc::UINT16, n, out, y0, y1); break;
        case OIIO::TypeDesc::INT16: ok = read_as<std::int16_t>(in, subimage, OIIO::TypeDesc::INT16, n, out, y0, y1); break;
        case OIIO::TypeDesc::UINT32: ok = read_as<std::uint32_t>(in, subimage, OIIO::TypeDesc::UINT32, n, out, y0, y1); break;
        case OIIO::TypeDesc::INT32: ok = read_as<std::int32_t>(in, subimage, OIIO::TypeDesc::INT32, n, out, y0, y1); break;
        default: ok = read_pixels(in, subimage, OIIO::TypeDesc::FLOAT, out, y0, y1); break;
    }
    return ok && !in.has_error();
}

/// OpenEXR 3.1 allocates whatever a header attribute declares (a 200-byte file claiming a 2 GB
/// string attribute made it allocate 2 GB; found by `make fuzz`). So before OpenImageIO opens an
/// OpenEXR file, walk its header(s) and refuse an attribute larger than the rest of the file.
/// Layout: magic 76 2f 31 01, version (bit 12: multi-part), then per header the attributes
/// name\0 type\0 size(int32 LE) value[size], ended by an empty name; multi-part files end with
/// an empty header.
void check_exr_header(const fs::path& file, const std::string& where, const std::string& field) {
    std::ifstream in(file, std::ios::binary);
    unsigned char head[8];
    if (!in.read(reinterpret_cast<char*>(head), 8) || head[0] != 0x76 || head[1] != 0x2f || head[2] != 0x31 || head[3] != 0x01)
        return;  // not OpenEXR (or too short): OpenImageIO decides
    std::error_code ec;
    const std::uint64_t size = fs::file_size(file, ec);
    const bool multipart = (head[5] & 0x10) != 0;
    auto bad = [&](const std::string& what) {
        throw_error<IoError>(where, ": ", field, " file ", quoted(file), " is not a valid OpenEXR file: ", what,
                             "; expected a complete header (truncated or corrupt?)");
    };
    auto read_name = [&](std::string& out) {
        out.clear();
        for (char c; in.get(c);) {
            if (c == '\0') return true;
            if (out.size() >= 255) bad("a header name longer than 255 bytes");
            out.push_back(c);
        }
        return false;
    };
    for (int header = 0; header < 1 << 16; ++header) {
        std::string name, type;
        std::size_t attributes = 0;
        for (;; ++attributes) {
            if (!read_name(name)) bad("the header ends inside an attribute name");
            if (name.empty()) break;
            if (!read_name(type)) bad("the header ends inside the type of attribute '" + name + "'");
            unsigned char n[4];
            if (!in.read(reinterpret_cast<char*>(n), 4)) bad("the header ends before the size of '" + name + "'");
            const std::uint32_t bytes = std::uint32_t(n[0]) | std::uint32_t(n[1]) << 8 | std::uint32_t(n[2]) << 16 |
                                        std::uint32_t(n[3]) << 24;
            const auto pos = static_cast<std::uint64_t>(in.tellg());
            if (bytes > size - std::min(size, pos))
                bad("attribute '" + name + "' declares " + std::to_string(bytes) + " bytes, more than the " +
                    std::to_string(size - std::min(size, pos)) + " left in the file");
            in.seekg(static_cast<std::streamoff>(bytes), std::ios::cur);
        }
        if (!multipart || attributes == 0) return;  // single part: one header; multi-part: ends with an empty one
    }
}

std::unique_ptr<OIIO::ImageInput> open_image(const fs::path& file, const std::string& where, const std::string& field) {
    require_regular(file, where, field, "an image file");
    check_exr_header(file, where, field);
    auto in = OIIO::ImageInput::open(file.string());
    if (!in || in->has_error()) {
        const std::string err = oiio_error(in.get());
        throw_error<IoError>(where, ": ", field, " file ", quoted(file),
                             " cannot be read as an image; expected TIFF/PNG/EXR/... readable by OpenImageIO, got: ", err);
    }
    return in;
}

void check_spec(const OIIO::ImageSpec& spec, const std::string& what, const std::string& where, const std::string& field) {
    if (spec.nchannels != 1)
        throw_error<ShapeError>(where, ": ", field, " ", what, " has ", spec.nchannels,
                                " channels; expected 1 (a grey image), got ", spec.nchannels);
    if (spec.depth > 1)
        throw_error<ShapeError>(where, ": ", field, " ", what, " is a volume (depth ", spec.depth,
                                "); expected a 2-D image, got depth ", spec.depth);
    if (!oiio_type_supported(spec.format))
        throw_error<InvalidArgument>(where, ": ", field, " ", what, " has pixel type ", spec.format.c_str(),
                                     "; expected 8/16/32-bit integers or 16/32/64-bit floats");
    if (spec.width <= 0 || spec.height <= 0)
        throw_error<ShapeError>(where, ": ", field, " ", what, " is ", spec.width, " x ", spec.height,
                                " pixels; expected a non-empty image");
}

/// One image file per frame.
/// What the OpenImageIO readers share: each frame's pixel type, whether every frame is scanline
/// (so rows are read alone), and reading a frame or its rows through read_span.
class OiioFrameReader : public FrameReader {
public:
    OiioFrameReader(std::string where, std::string field) : m_where(std::move(where)), m_field(std::move(field)) {}
    void read(std::size_t i, float* out) override { read_span(i, -1, -1, m_rows * m_cols, out); }
    bool reads_rows() const override { return m_scanlines; }
    void read_rows(std::size_t i, std::size_t first, std::size_t end, float* out) override {
        if (!m_scanlines) return FrameReader::read_rows(i, first, end, out);
        read_span(i, int(first), int(end), (end - first) * m_cols, out);
    }

protected:
    // Rows [y0, y1) of frame i (-1, -1: all), n floats, into out.
    virtual void read_span(std::size_t i, int y0, int y1, std::size_t n, float* out) = 0;
    std::vector<OIIO::TypeDesc> m_formats;
    std::string m_where, m_field;
    bool m_scanlines = true;  // every frame is scanline (not tiled): rows read alone
};

class ImageFilesReader final : public OiioFrameReader {
public:
    ImageFilesReader(const FrameSource& s, std::string where) : OiioFrameReader(std::move(where), s.field), m_files(s.files) {
        if (m_files.empty()) throw_error<IoError>(m_where, ": ", m_field, " lists no files; expected at least one image");
        m_formats.reserve(m_files.size());
        for (std::size_t i = 0; i < m_files.size(); ++i) {
            auto in = open_image(m_files[i], m_where, m_field);
            const OIIO::ImageSpec& spec = in->spec();
            check_spec(spec, quoted(m_files[i]), m_where, m_field);
            if (i == 0) {
                m_rows = static_cast<std::size_t>(spec.height);
                m_cols = static_cast<std::size_t>(spec.width);
                m_dtype = oiio_type_name(spec.format);
            } else if (static_cast<std::size_t>(spec.height) != m_rows || static_cast<std::size_t>(spec.width) != m_cols) {
                throw_error<ShapeError>(m_where, ": ", m_field, " file ", quoted(m_files[i]), " is ", spec.width, " x ",
                                        spec.height, " pixels (cols x rows); expected ", m_cols, " x ", m_rows,
                                        " like ", quoted(m_files[0]), ", got ", spec.width, " x ", spec.height);
            } else if (oiio_type_name(spec.format) != m_dtype) {
                // One 8-bit view among 16-bit ones is a different exposure scale, not more counts.
                throw_error<InvalidArgument>(m_where, ": ", m_field, " file ", quoted(m_files[i]), " has pixel type ",
                                             oiio_type_name(spec.format), "; expected ", m_dtype, " like ",
                                             quoted(m_files[0]), " (one pixel type per stack), got ",
                                             oiio_type_name(spec.format));
            }
            m_formats.push_back(spec.format);
            m_scanlines = m_scanlines && spec.tile_width == 0;
            in->close();
        }
        m_frames = m_files.size();
    }
    std::string describe(std::size_t i) const override { return quoted(m_files[i]); }

private:
    void read_span(std::size_t i, int y0, int y1, std::size_t n, float* out) override {
        auto in = open_image(m_files[i], m_where, m_field);
        if (!read_values(*in, 0, m_formats[i], n, out, y0, y1))
            throw_error<IoError>(m_where, ": ", m_field, " file ", quoted(m_files[i]),
                                 " could not be read (truncated or corrupt?): ", oiio_error(in.get()));
        in->close();
    }

    std::vector<fs::path> m_files;
};

/// One file, one subimage (page) per frame.
class MultipageReader final : public OiioFrameReader {
public:
    MultipageReader(const FrameSource& s, std::string where) : OiioFrameReader(std::move(where), s.field), m_file(s.files.at(0)) {
        m_in = open_image(m_file, m_where, m_field);
        std::size_t n = 0;
        while (m_in->seek_subimage(static_cast<int>(n), 0)) {
            const OIIO::ImageSpec& spec = m_in->spec();
            const std::string what = quoted(m_file) + " page " + std::to_string(n);
            check_spec(spec, what, m_where, m_field);
            if (n == 0) {
                m_rows = static_cast<std::size_t>(spec.height);
                m_cols = static_cast<std::size_t>(spec.width);
                m_dtype = oiio_type_name(spec.format);
            } else if (static_cast<std::size_t>(spec.height) != m_rows || static_cast<std::size_t>(spec.width) != m_cols) {
                throw_error<ShapeError>(m_where, ": ", m_field, " ", what, " is ", spec.width, " x ", spec.height,
                                        " pixels (cols x rows); expected ", m_cols, " x ", m_rows, " like page 0");
            } else if (oiio_type_name(spec.format) != m_dtype) {
                throw_error<InvalidArgument>(m_where, ": ", m_field, " ", what, " has pixel type ",
                                             oiio_type_name(spec.format), "; expected ", m_dtype,
                                             " like page 0 (one pixel type per stack), got ", oiio_type_name(spec.format));
            }
            m_formats.push_back(spec.format);
            m_scanlines = m_scanlines && spec.tile_width == 0;
            ++n;
        }
        (void)m_in->geterror();  // the failed seek past the last page is expected
        (void)OIIO::geterror();
        if (n == 0) throw_error<IoError>(m_where, ": ", m_field, " file ", quoted(m_file), " has no readable page");
        m_frames = n;
    }
    std::string describe(std::size_t i) const override { return quoted(m_file) + " page " + std::to_string(i); }

private:
    void read_span(std::size_t i, int y0, int y1, std::size_t n, float* out) override {
        if (!read_values(*m_in, static_cast<int>(i), m_formats[i], n, out, y0, y1))
            throw_error<IoError>(m_where, ": ", m_field, " ", describe(i), " could not be read (truncated or corrupt?): ",
                                 oiio_error(m_in.get()));
    }

    fs::path m_file;
    std::unique_ptr<OIIO::ImageInput> m_in;
};

// ---------------------------------------------------------------- raw

template <class T>
void convert_raw(const unsigned char* bytes, std::size_t n, bool swap, float* out) {
    for (std::size_t k = 0; k < n; ++k) {
        unsigned char b[sizeof(T)];
        std::memcpy(b, bytes + k * sizeof(T), sizeof(T));
        if (swap) std::reverse(b, b + sizeof(T));
        T v;
        std::memcpy(&v, b, sizeof(T));
        out[k] = static_cast<float>(v);
    }
}

class RawReader final : public FrameReader {
public:
    RawReader(const FrameSource& s, std::string where) : m_file(s.files.at(0)), m_layout(s.raw), m_where(std::move(where)), m_field(s.field) {
        std::error_code ec;
        require_regular(m_file, m_where, m_field, "a raw binary file");
        const std::uintmax_t size = fs::file_size(m_file, ec);
        if (ec) throw_error<IoError>(m_where, ": ", m_field, ".file ", quoted(m_file), " cannot be read: ", ec.message());
        m_frames = m_layout.shape[0];
        m_rows = m_layout.shape[1];
        m_cols = m_layout.shape[2];
        m_dtype = to_string(m_layout.dtype);
        const double expected = static_cast<double>(m_layout.header_bytes) +
                                static_cast<double>(m_frames) * static_cast<double>(m_rows) *
                                    static_cast<double>(m_cols) * static_cast<double>(raw_dtype_size(m_layout.dtype));
        if (static_cast<double>(size) < expected)
            throw_error<IoError>(m_where, ": ", m_field, ".file ", quoted(m_file), " is truncated: ", size,
                                 " bytes; expected header_bytes + frames*rows*cols*", raw_dtype_size(m_layout.dtype), " = ",
                                 m_layout.header_bytes, " + ", m_frames, "*", m_rows, "*", m_cols, "*",
                                 raw_dtype_size(m_layout.dtype), " = ", static_cast<std::uintmax_t>(expected),
                                 " bytes (shape, dtype ", m_dtype, ")");
        if (static_cast<double>(size) > expected)
            throw_error<IoError>(m_where, ": ", m_field, ".file ", quoted(m_file), " has ", size, " bytes; expected exactly ",
                                 static_cast<std::uintmax_t>(expected), " for shape [", m_frames, ", ", m_rows, ", ", m_cols,
                                 "], dtype ", m_dtype, ", header_bytes ", m_layout.header_bytes,
                                 ". Wrong shape, dtype or header?");
        m_in.open(m_file, std::ios::binary);
        if (!m_in) throw_error<IoError>(m_where, ": ", m_field, ".file ", quoted(m_file), " cannot be opened for reading");
    }
    void read(std::size_t i, float* out) override { read_rows(i, 0, m_rows, out); }
    bool reads_rows() const override { return true; }
    void read_rows(std::size_t i, std::size_t first, std::size_t end, float* out) override {
        const std::size_t n = (end - first) * m_cols, es = raw_dtype_size(m_layout.dtype);
        std::vector<unsigned char> bytes(n * es);
        m_in.seekg(static_cast<std::streamoff>(m_layout.header_bytes + (i * m_rows + first) * m_cols * es));
        m_in.read(reinterpret_cast<char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
        if (!m_in) throw_error<IoError>(m_where, ": ", m_field, " ", describe(i), " could not be read (file changed?)");
        const bool swap = m_layout.big_endian != (std::endian::native == std::endian::big);
        switch (m_layout.dtype) {
            case RawDtype::uint8: convert_raw<std::uint8_t>(bytes.data(), n, swap, out); break;
            case RawDtype::int8: convert_raw<std::int8_t>(bytes.data(), n, swap, out); break;
            case RawDtype::uint16: convert_raw<std::uint16_t>(bytes.data(), n, swap, out); break;
            case RawDtype::int16: convert_raw<std::int16_t>(bytes.data(), n, swap, out); break;
            case RawDtype::uint32: convert_raw<std::uint32_t>(bytes.data(), n, swap, out); break;
            case RawDtype::int32: convert_raw<std::int32_t>(bytes.data(), n, swap, out); break;
            case RawDtype::float32: convert_raw<float>(bytes.data(), n, swap, out); break;
            case RawDtype::float64: convert_raw<double>(bytes.data(), n, swap, out); break;
        }
    }
    std::string describe(std::size_t i) const override { return quoted(m_file) + " frame " + std::to_string(i); }

private:
    fs::path m_file;
    RawLayout m_layout;
    std::ifstream m_in;
    std::string m_where, m_field;
};

// ---------------------------------------------------------------- HDF5

/// HDF5 builds without --enable-threadsafe must not be entered by two threads at once (the GIL
/// is released around loading): every HDF5 call in D2VR holds this lock.
std::recursive_mutex& h5_mutex() {
    static std::recursive_mutex m;
    return m;
}

/// Holds the HDF5 lock and silences the error stack printer for the scope (D2VR never prints; it
/// throws).
class H5Quiet {
public:
    H5Quiet() : m_lock(h5_mutex()) {
        H5Eget_auto2(H5E_DEFAULT, &m_func, &m_data);
        H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
    }
    ~H5Quiet() { H5Eset_auto2(H5E_DEFAULT, m_func, m_data); }
    H5Quiet(const H5Quiet&) = delete;
    H5Quiet& operator=(const H5Quiet&) = delete;

private:
    std::lock_guard<std::recursive_mutex> m_lock;
    H5E_auto2_t m_func = nullptr;
    void* m_data = nullptr;
};

/// An HDF5 identifier closed on scope exit, under the HDF5 lock (so a member or a local closes
/// safely wherever it goes: no caller closes by hand).
class H5Id {
public:
    H5Id() = default;
    H5Id(hid_t id, herr_t (*close)(hid_t)) : m_id(id), m_close(close) {}
    H5Id(H5Id&& o) noexcept : m_id(o.m_id), m_close(o.m_close) { o.m_id = -1; }
    H5Id& operator=(H5Id&& o) noexcept {
        if (this != &o) {
            reset();
            m_id = o.m_id;
            m_close = o.m_close;
            o.m_id = -1;
        }
        return *this;
    }
    ~H5Id() { reset(); }
    hid_t get() const { return m_id; }
    bool ok() const { return m_id >= 0; }
    void reset() {
        if (m_id >= 0 && m_close) {
            std::lock_guard<std::recursive_mutex> lock(h5_mutex());
            m_close(m_id);
        }
        m_id = -1;
    }

private:
    hid_t m_id = -1;
    herr_t (*m_close)(hid_t) = nullptr;
};

H5Id open_h5_file(const fs::path& file, const std::string& where, const std::string& field) {
    require_regular(file, where, field, "an HDF5 file");
    if (H5Fis_hdf5(file.string().c_str()) <= 0)
        throw_error<IoError>(where, ": ", field, " file ", quoted(file), " is not an HDF5 file; expected HDF5 (Data Exchange)");
    H5Id f(H5Fopen(file.string().c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose);
    if (!f.ok()) throw_error<IoError>(where, ": ", field, " file ", quoted(file), " cannot be opened by HDF5");
    return f;
}

/// Whether each link of an absolute or relative path exists (H5Lexists needs the parents first).
bool h5_link_exists(hid_t file, const std::string& path) {
    std::string partial;
    std::size_t start = path.empty() || path[0] != '/' ? 0 : 1;
    if (start == 1) partial = "/";
    while (start <= path.size()) {
        std::size_t end = path.find('/', start);
        if (end == std::string::npos) end = path.size();
        if (end > start) {
            if (!partial.empty() && partial.back() != '/') partial += '/';
            partial += path.substr(start, end - start);
            if (H5Lexists(file, partial.c_str(), H5P_DEFAULT) <= 0) return false;
        }
        start = end + 1;
    }
    return true;
}

H5Id open_h5_dataset(hid_t file, const fs::path& name, const std::string& dataset, const std::string& where,
                     const std::string& field) {
    if (!h5_link_exists(file, dataset))
        throw_error<IoError>(where, ": ", field, ".dataset '", dataset, "' is not in ", quoted(name),
                             "; expected an existing dataset (Data Exchange: /exchange/data, data_white, data_dark, theta)");
    H5Id d(H5Dopen2(file, dataset.c_str(), H5P_DEFAULT), H5Dclose);
    if (!d.ok()) throw_error<IoError>(where, ": ", field, ".dataset '", dataset, "' in ", quoted(name), " is not a dataset");
    return d;
}

std::string h5_type_name(hid_t type) {
    const H5T_class_t c = H5Tget_class(type);
    const std::size_t size = H5Tget_size(type);
    if (c == H5T_FLOAT) return "float" + std::to_string(8 * size);
    if (c == H5T_INTEGER) return (H5Tget_sign(type) == H5T_SGN_NONE ? "uint" : "int") + std::to_string(8 * size);
    return "non-numeric";
}

class Hdf5Reader final : public FrameReader {
public:
    Hdf5Reader(const FrameSource& s, std::string where) : m_file(s.files.at(0)), m_dataset(s.dataset), m_where(std::move(where)), m_field(s.field) {
        H5Quiet quiet;
        probe();
    }
    void probe() {
        m_h5 = open_h5_file(m_file, m_where, m_field);
        m_ds = open_h5_dataset(m_h5.get(), m_file, m_dataset, m_where, m_field);
        H5Id type(H5Dget_type(m_ds.get()), H5Tclose);
        const H5T_class_t c = H5Tget_class(type.get());
        m_dtype = h5_type_name(type.get());
        if (c != H5T_INTEGER && c != H5T_FLOAT)
            throw_error<InvalidArgument>(m_where, ": ", m_field, ".dataset '", m_dataset, "' in ", quoted(m_file), " holds ",
                                         m_dtype, " data; expected integers or floats");
        H5Id space(H5Dget_space(m_ds.get()), H5Sclose);
        const int rank = H5Sget_simple_extent_ndims(space.get());
        if (rank != 2 && rank != 3)
            throw_error<ShapeError>(m_where, ": ", m_field, ".dataset '", m_dataset, "' in ", quoted(m_file), " has ", rank,
                                    " dimensions; expected 3 (frames, rows, cols) or 2 (rows, cols)");
        hsize_t dims[3] = {1, 1, 1};
        H5Sget_simple_extent_dims(space.get(), rank == 3 ? dims : dims + 1, nullptr);
        m_rank = rank;
        m_frames = static_cast<std::size_t>(dims[0]);
        m_rows = static_cast<std::size_t>(dims[1]);
        m_cols = static_cast<std::size_t>(dims[2]);
        if (m_frames == 0 || m_rows == 0 || m_cols == 0)
            throw_error<ShapeError>(m_where, ": ", m_field, ".dataset '", m_dataset, "' in ", quoted(m_file), " is ", m_frames,
                                    " x ", m_rows, " x ", m_cols, "; expected a non-empty stack");
    }
    void read(std::size_t i, float* out) override { read_rows(i, 0, m_rows, out); }
    bool reads_rows() const override { return true; }
    void read_rows(std::size_t i, std::size_t first, std::size_t end, float* out) override {
        H5Quiet quiet;
        H5Id fspace(H5Dget_space(m_ds.get()), H5Sclose);
        hsize_t start[3] = {static_cast<hsize_t>(i), static_cast<hsize_t>(first), 0};
        hsize_t count[3] = {1, static_cast<hsize_t>(end - first), static_cast<hsize_t>(m_cols)};
        const int off = m_rank == 3 ? 0 : 1;
        H5Sselect_hyperslab(fspace.get(), H5S_SELECT_SET, start + off, nullptr, count + off, nullptr);
        H5Id mspace(H5Screate_simple(m_rank, count + off, nullptr), H5Sclose);
        if (H5Dread(m_ds.get(), H5T_NATIVE_FLOAT, mspace.get(), fspace.get(), H5P_DEFAULT, out) < 0)
            throw_error<IoError>(m_where, ": ", m_field, " ", describe(i), " could not be read (corrupt file?)");
    }
    Hdf5Reader(const Hdf5Reader&) = delete;
    Hdf5Reader& operator=(const Hdf5Reader&) = delete;
    std::string describe(std::size_t i) const override {
        return quoted(m_file) + " " + m_dataset + "[" + std::to_string(i) + "]";
    }

private:
    fs::path m_file;
    std::string m_dataset;
    std::string m_where, m_field;
    H5Id m_h5, m_ds;  // the dataset closes first (reverse order), each under the lock
    int m_rank = 3;
};

class ValueReader final : public FrameReader {
public:
    ValueReader(const FrameSource& s, std::size_t rows, std::size_t cols) : m_value(static_cast<float>(s.value)) {
        m_frames = 1;
        m_rows = rows;
        m_cols = cols;
        m_dtype = "value";
    }
    void read(std::size_t, float* out) override { std::fill(out, out + m_rows * m_cols, m_value); }
    std::string describe(std::size_t) const override { return "value " + std::to_string(m_value); }

private:
    float m_value;
};

/// A 2-D sinogram (angles x columns) stored as one frame, seen as one-row frames: frame i is
/// row i of the stored image. The stored frame is read once, on the first read.
class SinogramReader final : public FrameReader {
public:
    SinogramReader(std::unique_ptr<FrameReader> inner, const std::string& where, const std::string& field)
        : m_inner(std::move(inner)) {
        if (m_inner->frames() != 1)
            throw_error<ShapeError>(where, ": ", field, ".layout is sinogram but ", m_inner->describe(0), " holds ",
                                    m_inner->frames(), " frames; expected one 2-D image (angles x columns), got ",
                                    m_inner->frames(), " frames");
        m_frames = m_inner->rows();
        m_rows = 1;
        m_cols = m_inner->cols();
        m_dtype = m_inner->dtype();
    }
    void read(std::size_t i, float* out) override {
        if (m_sino.empty()) {
            m_sino.resize(m_frames * m_cols);
            m_inner->read(0, m_sino.data());
        }
        std::copy_n(m_sino.data() + i * m_cols, m_cols, out);
    }
    std::string describe(std::size_t i) const override { return m_inner->describe(0) + " row " + std::to_string(i); }

private:
    std::unique_ptr<FrameReader> m_inner;
    std::vector<float> m_sino;
};

std::unique_ptr<FrameReader> open_stored(const FrameSource& s, const std::string& where, std::size_t rows,
                                         std::size_t cols) {
    switch (s.kind) {
        case FrameSource::Kind::files: return std::make_unique<ImageFilesReader>(s, where);
        case FrameSource::Kind::multipage_tiff: return std::make_unique<MultipageReader>(s, where);
        case FrameSource::Kind::raw: return std::make_unique<RawReader>(s, where);
        case FrameSource::Kind::hdf5: return std::make_unique<Hdf5Reader>(s, where);
        case FrameSource::Kind::value: return std::make_unique<ValueReader>(s, rows, cols);
        case FrameSource::Kind::none: break;
    }
    throw_error<InternalError>(where, ": ", s.field, " has no frames to open");
}

}  // namespace

std::unique_ptr<FrameReader> open_frames(const FrameSource& s, const std::string& where, std::size_t rows, std::size_t cols) {
    if (s.sinogram && s.kind != FrameSource::Kind::value)
        return std::make_unique<SinogramReader>(open_stored(s, where, rows, cols), where, s.field);
    return open_stored(s, where, rows, cols);
}

bool hdf5_has_dataset(const fs::path& file, const std::string& dataset) {
    H5Quiet quiet;
    std::error_code ec;
    if (!fs::is_regular_file(file, ec) || H5Fis_hdf5(file.string().c_str()) <= 0) return false;
    H5Id f(H5Fopen(file.string().c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose);
    return f.ok() && h5_link_exists(f.get(), dataset);
}

std::vector<double> hdf5_read_vector(const fs::path& file, const std::string& dataset, const std::string& where,
                                     std::optional<std::size_t> expected) {
    H5Quiet quiet;
    H5Id f = open_h5_file(file, where, "angles");
    H5Id d = open_h5_dataset(f.get(), file, dataset, where, "angles");
    H5Id space(H5Dget_space(d.get()), H5Sclose);
    const int rank = H5Sget_simple_extent_ndims(space.get());
    const hssize_t n = H5Sget_simple_extent_npoints(space.get());
    H5Id type(H5Dget_type(d.get()), H5Tclose);
    const H5T_class_t c = H5Tget_class(type.get());
    if (rank != 1 || (c != H5T_INTEGER && c != H5T_FLOAT))
        throw_error<ShapeError>(where, ": angles.dataset '", dataset, "' in ", quoted(file), " is ", h5_type_name(type.get()),
                                " with ", rank, " dimensions; expected a 1-D numeric dataset (one angle per view)");
    if (static_cast<std::uintmax_t>(n) > kMaxViews)  // a declared count, checked before reading (angles.hpp)
        throw_error<ShapeError>(where, ": angles.dataset '", dataset, "' in ", quoted(file), " has ", n,
                                " entries; expected at most ", kMaxViews, " (one angle per view)");
    // The declared size is checked before anything is allocated: a corrupt or hostile header
    // may claim 2e9 entries.
    if (expected && static_cast<std::size_t>(n) != *expected)
        throw_error<ShapeError>(where, ": angles.dataset '", dataset, "' in ", quoted(file), " has ", n,
                                " entries; expected one angle per view, ", *expected, " (the images' frame count), got ", n);
    std::vector<double> out(static_cast<std::size_t>(n));
    if (n > 0 && H5Dread(d.get(), H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, out.data()) < 0)
        throw_error<IoError>(where, ": angles.dataset '", dataset, "' in ", quoted(file), " could not be read");
    return out;
}

// ---------------------------------------------------------------- writers
// Each writes a new file inside save_projection_set's temporary folder (AtomicDir) with checked
// writes (OutputFile) and fsyncs it; the folder's commit syncs the folders and renames it.

void write_float_image(const fs::path& file, const float* data, std::size_t rows, std::size_t cols) {
    OutputFile out(file, "save_projection_set", file);
    const OIIO::ImageSpec spec(static_cast<int>(cols), static_cast<int>(rows), 1, OIIO::TypeDesc::FLOAT);
    const float* const images[1] = {data};
    write_oiio_images(out, file.string(), spec, images, 1);
    out.sync_and_close();
}

void write_uint16_image(const fs::path& file, const std::uint16_t* data, std::size_t rows, std::size_t cols,
                        const std::string& where) {
    // OpenImageIO quantises float to uint16 as round(f * 65535): n / 65535 in float (24-bit
    // mantissa) comes back as exactly n (tested: XtekIo.RoundTrip reads back the written counts).
    std::vector<float> scaled(rows * cols);
    for (std::size_t k = 0; k < scaled.size(); ++k) scaled[k] = static_cast<float>(data[k]) / 65535.0f;
    OutputFile out(file, where, file);
    const OIIO::ImageSpec spec(static_cast<int>(cols), static_cast<int>(rows), 1, OIIO::TypeDesc::UINT16);
    const float* const images[1] = {scaled.data()};
    write_oiio_images(out, file.string(), spec, images, 1);
    out.sync_and_close();
}

void write_multipage_tiff(const fs::path& file, const float* data, std::size_t frames, std::size_t rows, std::size_t cols) {
    OutputFile out(file, "save_projection_set", file);
    const OIIO::ImageSpec spec(static_cast<int>(cols), static_cast<int>(rows), 1, OIIO::TypeDesc::FLOAT);
    std::vector<const float*> pages(frames);
    for (std::size_t i = 0; i < frames; ++i) pages[i] = data + i * rows * cols;
    write_oiio_images(out, file.string(), spec, pages.data(), frames);
    out.sync_and_close();
}

void write_raw_float(const fs::path& file, const float* data, std::size_t count) {
    OutputFile out(file, "save_projection_set", file);
    if constexpr (std::endian::native == std::endian::little) {
        out.write(data, count * sizeof(float));
    } else {
        std::vector<unsigned char> chunk;
        for (std::size_t k0 = 0; k0 < count; k0 += 1 << 16) {
            const std::size_t n = std::min<std::size_t>(count - k0, 1 << 16);
            chunk.resize(4 * n);
            for (std::size_t k = 0; k < n; ++k) {
                std::memcpy(chunk.data() + 4 * k, data + k0 + k, 4);
                std::reverse(chunk.data() + 4 * k, chunk.data() + 4 * k + 4);
            }
            out.write(chunk.data(), chunk.size());
        }
    }
    out.sync_and_close();
}

void write_hdf5_exchange(const fs::path& file, const float* data, std::size_t frames, std::size_t rows, std::size_t cols,
                         const std::vector<double>& theta_deg, const std::vector<float>& white,
                         const std::vector<float>& dark) {
    // HDF5 builds the file in memory (core driver, no backing store) and D2VR writes the image
    // with checked writes. Letting HDF5 write the file itself reports a full disk, but a failed
    // write leaves HDF5 with a file it cannot close, and the process crashes at exit (in HDF5's
    // cleanup); in memory nothing of HDF5 can fail that way. Costs the file's size twice, briefly.
    OutputFile out(file, "save_projection_set", file);
    const double data_bytes = static_cast<double>(frames) * static_cast<double>(rows) * static_cast<double>(cols) * 4.0 +
                              8.0 * static_cast<double>(theta_deg.size()) + 4.0 * static_cast<double>(white.size() + dark.size());
    check_allocation("save_projection_set: HDF5 file image", 2.0 * data_bytes);
    std::vector<unsigned char> image;
    {
        H5Quiet quiet;
        auto failed = [&](const std::string& step) {
            throw_error<IoError>("save_projection_set: writing ", quoted(file), " failed at ", step, " (HDF5, in memory)");
        };
        H5Id fapl(H5Pcreate(H5P_FILE_ACCESS), H5Pclose);
        const auto increment = static_cast<std::size_t>(std::min(data_bytes + (1 << 20), 1.0 * (1u << 30)));
        if (!fapl.ok() || H5Pset_fapl_core(fapl.get(), increment, false) < 0) failed("the memory driver");
        H5Id f(H5Fcreate(file.string().c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, fapl.get()), H5Fclose);
        if (!f.ok()) failed("creating the file");
        const hid_t fid = f.get();
        {
            H5Id g(H5Gcreate2(fid, "/exchange", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Gclose);
            if (!g.ok()) failed("/exchange");
        }
        auto put = [&](const char* name, hid_t mem_type, hid_t file_type, int rank, const hsize_t* dims, const void* buf) {
            H5Id space(H5Screate_simple(rank, dims, nullptr), H5Sclose);
            H5Id d(H5Dcreate2(fid, name, file_type, space.get(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Dclose);
            if (!space.ok() || !d.ok() || H5Dwrite(d.get(), mem_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, buf) < 0)
                failed(std::string("dataset ") + name);
        };
        const hsize_t dims[3] = {frames, rows, cols};
        put("/exchange/data", H5T_NATIVE_FLOAT, H5T_IEEE_F32LE, 3, dims, data);
        const hsize_t nt = theta_deg.size();
        put("/exchange/theta", H5T_NATIVE_DOUBLE, H5T_IEEE_F64LE, 1, &nt, theta_deg.data());
        const hsize_t fd[3] = {1, rows, cols};
        if (!white.empty()) put("/exchange/data_white", H5T_NATIVE_FLOAT, H5T_IEEE_F32LE, 3, fd, white.data());
        if (!dark.empty()) put("/exchange/data_dark", H5T_NATIVE_FLOAT, H5T_IEEE_F32LE, 3, fd, dark.data());
        {
            // Data Exchange marks its layout with a string dataset /implements = "exchange".
            H5Id st(H5Tcopy(H5T_C_S1), H5Tclose);
            const char* impl = "exchange";
            if (!st.ok() || H5Tset_size(st.get(), std::strlen(impl)) < 0) failed("/implements");
            H5Id sc(H5Screate(H5S_SCALAR), H5Sclose);
            H5Id di(H5Dcreate2(fid, "/implements", st.get(), sc.get(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Dclose);
            if (!di.ok() || H5Dwrite(di.get(), st.get(), H5S_ALL, H5S_ALL, H5P_DEFAULT, impl) < 0) failed("/implements");
        }
        if (H5Fflush(fid, H5F_SCOPE_GLOBAL) < 0) failed("flush");
        const ssize_t n = H5Fget_file_image(fid, nullptr, 0);
        if (n <= 0) failed("the file image");
        image.resize(static_cast<std::size_t>(n));
        if (H5Fget_file_image(fid, image.data(), image.size()) != n) failed("the file image");
    }
    out.write(image.data(), image.size());
    out.sync_and_close();
}

}  // namespace d2vr::detail
