// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// Checks on the files a manifest or a caller names, made before anything opens them: a FIFO,
// a device or a folder given where a file is expected would block a reader forever or fail
// with a confusing message, and a symlink loop would escape as an untyped filesystem error.
// One helper, used for every input file (angles, frames, flat/dark, raw, HDF5, the manifest).
#include <filesystem>
#include <string>

namespace d2vr::detail {

/// Throws IoError naming `where`, `field` and the path when `path` exists but is not a regular
/// file (after following symlinks): a FIFO, socket, device or folder, or when its status cannot
/// be read (a symlink loop, a permission problem). A path that does not exist passes: the reader
/// that opens it reports that with its own, more specific message.
void require_regular_file(const std::filesystem::path& path, const std::string& where, const std::string& field);

/// What kind of thing `path` is, for messages: "a FIFO", "a folder", "a character device", ...
std::string describe_file_type(std::filesystem::file_type type);

}  // namespace d2vr::detail
