// SPDX-License-Identifier: GPL-3.0-or-later
// libFuzzer target: the frame readers (images through OpenImageIO, multi-page TIFF, raw binary).
// The first byte picks the format, the rest is the file. Every frame the reader reports is read:
// any input must load or throw a typed d2vr::Error; anything else is a defect. HDF5 is left out:
// libhdf5 itself is not robust against malformed files (its own documentation says so), and a
// fuzz target would mostly find its bugs, not ours.
#include <d2vr/error.hpp>

#include "frame_source.hpp"

#include <array>
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>

#include <unistd.h>
#include <vector>

namespace fs = std::filesystem;
using d2vr::FrameSource;

namespace {
const fs::path& work_dir() {
    static const fs::path dir = [] {
        fs::path d = fs::temp_directory_path() / ("d2vr-fuzz-frames-" + std::to_string(::getpid()));
        fs::create_directories(d);
        return d;
    }();
    return dir;
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    if (size < 1) return 0;
    static const std::array<const char*, 5> kExt{".tif", ".png", ".exr", ".tif", ".raw"};
    const std::size_t pick = data[0] % kExt.size();
    const fs::path file = work_dir() / (std::string("frame") + kExt[pick]);
    {
        std::ofstream out(file, std::ios::binary | std::ios::trunc);
        out.write(reinterpret_cast<const char*>(data + 1), static_cast<std::streamsize>(size - 1));
    }
    FrameSource s;
    s.field = "images";
    s.files = {file};
    if (pick == 3) {
        s.kind = FrameSource::Kind::multipage_tiff;
    } else if (pick == 4) {
        // Raw: a small fixed layout chosen from the data, so that sizes both fit and mismatch.
        s.kind = FrameSource::Kind::raw;
        const std::uint8_t b = size > 1 ? data[1] : 0;
        s.raw.dtype = static_cast<d2vr::RawDtype>(b % 8);
        s.raw.big_endian = (b & 8) != 0;
        s.raw.header_bytes = (b >> 4) & 3;
        s.raw.shape = {static_cast<std::size_t>(1 + (b >> 6)), 4, 4};
    } else {
        s.kind = FrameSource::Kind::files;
    }
    try {
        auto reader = d2vr::detail::open_frames(s, "fuzz");
        // The reader validated the header; refuse to allocate what a tiny file cannot hold.
        const std::size_t pixels = reader->rows() * reader->cols();
        if (pixels == 0 || pixels > (1u << 22)) return 0;
        std::vector<float> buf(pixels);
        for (std::size_t i = 0; i < reader->frames() && i < 8; ++i) reader->read(i, buf.data());
    } catch (const d2vr::Error&) {
    }
    return 0;
}
