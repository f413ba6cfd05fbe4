// SPDX-License-Identifier: GPL-3.0-or-later
// Refusing non-regular input files before they are opened (see file_checks.hpp).
#include <d2vr/error.hpp>
#include <d2vr/file_checks.hpp>

namespace d2vr::detail {

namespace fs = std::filesystem;

std::string describe_file_type(fs::file_type type) {
    switch (type) {
        case fs::file_type::regular: return "a regular file";
        case fs::file_type::directory: return "a folder";
        case fs::file_type::symlink: return "a symbolic link";
        case fs::file_type::block: return "a block device";
        case fs::file_type::character: return "a character device";
        case fs::file_type::fifo: return "a FIFO (named pipe)";
        case fs::file_type::socket: return "a socket";
        case fs::file_type::not_found: return "missing";
        default: return "not a regular file";
    }
}

void require_regular_file(const fs::path& path, const std::string& where, const std::string& field) {
    std::error_code ec;
    const fs::file_status st = fs::status(path, ec);  // follows symlinks; never opens (a FIFO would block)
    if (st.type() == fs::file_type::not_found) return;
    if (ec)
        throw_error<IoError>(where, ": ", field, " '", path.string(), "' cannot be examined (", ec.message(),
                             "); expected a readable regular file");
    if (st.type() != fs::file_type::regular)
        throw_error<IoError>(where, ": ", field, " '", path.string(), "' is ", describe_file_type(st.type()),
                             "; expected a regular file");
}

}  // namespace d2vr::detail
