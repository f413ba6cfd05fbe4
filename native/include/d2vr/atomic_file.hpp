// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// Durable writes: the one place where D2VR puts a file or a folder on disk. Everything is written
// to a temporary beside the target (".<name>.d2vr-tmp-<pid>-<n>-<host>"), with every write and the
// close checked, fsync'd, renamed over the target, and the folder fsync'd. On any failure the
// temporary goes and the old target is left exactly as it was; the error is an IoError naming the
// target and the OS reason ("No space left on device", "File too large"). Temporaries left by a
// killed process (pid no longer alive on this host) are removed on the next write into the folder.
// New files get the usual 0666 & ~umask permissions.
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>

namespace d2vr::detail {

/// The pid and host a D2VR temporary name carries.
struct TempOwner {
    long pid = 0;
    std::string host;
};

/// A fresh temporary name beside `target`: ".<target name>.d2vr-tmp-<pid>-<n>-<host>".
std::filesystem::path temp_path_for(const std::filesystem::path& target);
/// The owner of a D2VR temporary name (a file name, no folder), or none if it is not one.
std::optional<TempOwner> parse_temp_name(const std::string& filename);
/// Removes the temporaries (files or folders) of dead processes of this host in `folder`; never
/// a live process's, never another host's. Returns how many went. Never throws.
std::size_t remove_stale_temps(const std::filesystem::path& folder) noexcept;

/// Throws IoError "<where>: writing '<shown>' failed (<step>): <OS reason>; ...".
[[noreturn]] void throw_write_error(const std::string& where, const std::filesystem::path& shown, int err,
                                    const char* step);
/// fsync of a file or folder by path; throws IoError naming `shown` on failure.
void sync_path(const std::filesystem::path& path, const std::string& where, const std::filesystem::path& shown,
               bool folder);

/// A new file (created exclusively, mode 0666 & ~umask, open read-write) written with checked
/// POSIX calls. Unless sync_and_close() succeeded, the destructor closes and removes it.
class OutputFile {
public:
    /// `where` ("write_image") and `shown` (the target the user named) go into messages.
    OutputFile(std::filesystem::path path, std::string where, std::filesystem::path shown);
    /// Unless sync_and_close() succeeded: closes and removes the file.
    ~OutputFile();
    OutputFile(const OutputFile&) = delete;
    OutputFile& operator=(const OutputFile&) = delete;

    /// The open descriptor (read-write), -1 after sync_and_close().
    int fd() const { return m_fd; }
    /// Where the bytes go (a temporary for AtomicFile).
    const std::filesystem::path& path() const { return m_path; }
    /// The path messages name (the target).
    const std::filesystem::path& shown() const { return m_shown; }
    /// The function messages start with.
    const std::string& where() const { return m_where; }

    /// Appends at the end of what this object wrote so far; throws IoError on any failure.
    void write(const void* data, std::size_t bytes);
    /// Writes at `offset`; returns the bytes written and sets err (0 on success). No throw.
    std::size_t try_pwrite(const void* data, std::size_t bytes, std::uint64_t offset, int& err) noexcept;
    /// Reads at `offset` (for writers that read back what they wrote, e.g. libtiff). No throw.
    std::size_t try_pread(void* data, std::size_t bytes, std::uint64_t offset) noexcept;
    /// fsync, checked (a delayed-allocation file system may report a full disk only here).
    void sync();
    /// fsync, then close, each checked; the file stays.
    void sync_and_close();
    /// Why a write made by another library through the path (an ofstream that does not report)
    /// fell short: tries to extend the file by one byte and returns that errno (0 if it could).
    int probe_write_errno() noexcept;
    /// Throws IoError for `err` at `step`, naming the target (the file is removed by the destructor).
    [[noreturn]] void fail(int err, const char* step) const;

private:
    std::filesystem::path m_path, m_shown;
    std::string m_where;
    int m_fd = -1;
    bool m_kept = false;
    std::uint64_t m_end = 0;
};

/// A file that appears at `target` complete or not at all.
class AtomicFile {
public:
    /// Checks that the folder exists, removes stale temporaries there, creates the temporary.
    AtomicFile(const std::filesystem::path& target, std::string where);
    /// The temporary, to write into.
    OutputFile& file() { return m_file; }
    /// The path the file appears at on commit().
    const std::filesystem::path& target() const { return m_target; }
    /// fsync + close, rename over the target, fsync the folder. On failure the temporary goes.
    void commit();

private:
    std::filesystem::path m_target;
    OutputFile m_file;
};

/// Writes `bytes` to `target` through an AtomicFile (complete or not at all): for small text
/// outputs such as a render's statistics JSON. `where` starts the messages.
void write_file_atomically(const std::filesystem::path& target, const std::string& bytes, const std::string& where);

/// A folder that appears at `target` complete or not at all. Files inside are written with
/// OutputFile (each fsync'd); commit() fsyncs every folder of the tree, renames it into place
/// (an existing target moves aside first and goes after) and fsyncs the parent.
class AtomicDir {
public:
    /// Checks that the parent exists, removes stale temporaries there, creates the temporary folder.
    AtomicDir(const std::filesystem::path& target, std::string where);
    /// Unless committed: removes the temporary folder and everything in it.
    ~AtomicDir();
    AtomicDir(const AtomicDir&) = delete;
    AtomicDir& operator=(const AtomicDir&) = delete;
    /// The temporary folder, to write into.
    const std::filesystem::path& path() const { return m_tmp; }
    /// Into place; `replace` allows an existing target folder to be replaced.
    void commit(bool replace);

private:
    std::filesystem::path m_target, m_tmp;
    std::string m_where;
    bool m_done = false;
};

}  // namespace d2vr::detail
