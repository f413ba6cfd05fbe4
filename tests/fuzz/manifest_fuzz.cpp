// SPDX-License-Identifier: GPL-3.0-or-later
// libFuzzer target: manifest text -> parse_manifest. Any input must either parse or throw a typed
// d2vr::Error; a crash, a hang, a sanitizer report or any other exception is a defect.
// The base folder holds a few small files so that paths in the input can resolve to something.
#include <d2vr/error.hpp>
#include <d2vr/manifest.hpp>

#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

#include <unistd.h>

namespace fs = std::filesystem;

namespace {
const fs::path& base_dir() {
    static const fs::path dir = [] {
        fs::path d = fs::temp_directory_path() / ("d2vr-fuzz-manifest-" + std::to_string(::getpid()));
        fs::create_directories(d / "tiffs");
        std::ofstream(d / "angles.txt") << "0\n1\n2\n3\n";
        std::ofstream(d / "angles_bad.txt") << "0\nx\n";
        std::ofstream(d / "tiffs" / "p_0.tif") << "not a tiff";
        return d;
    }();
    return dir;
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    const std::string text(reinterpret_cast<const char*>(data), size);
    try {
        (void)d2vr::parse_manifest(text, base_dir(), "fuzz.json");
    } catch (const d2vr::Error&) {
        // Refused with a typed error: the expected outcome for bad input.
    }
    return 0;
}
