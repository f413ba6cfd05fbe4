// SPDX-License-Identifier: GPL-3.0-or-later
// Durable writes (see atomic_file.hpp): checked POSIX calls, fsync before rename, fsync of the
// folder after it, and the removal of temporaries that killed processes left behind.
#include <d2vr/atomic_file.hpp>
#include <d2vr/error.hpp>

#include <atomic>
#include <cerrno>
#include <csignal>
#include <cstring>
#include <system_error>

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

namespace d2vr::detail {

namespace fs = std::filesystem;

namespace {

constexpr const char* kTag = ".d2vr-tmp-";

/// This host's name as it goes into temporary names: [A-Za-z0-9._-], at most 64 characters.
const std::string& host_tag() {
    static const std::string tag = [] {
        char buf[256] = {};
        if (gethostname(buf, sizeof buf - 1) != 0) buf[0] = '\0';
        std::string s;
        for (const char* p = buf; *p && s.size() < 64; ++p) {
            const char c = *p;
            const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '.' ||
                            c == '_' || c == '-';
            s += ok ? c : '_';
        }
        return s.empty() ? std::string("localhost") : s;
    }();
    return tag;
}

/// Whether process `pid` of this host is gone (kill(pid, 0) answers ESRCH). EPERM: alive.
bool process_is_dead(long pid) {
    if (pid <= 0) return false;  // 0 and negatives address process groups: never ask about them
    return ::kill(static_cast<pid_t>(pid), 0) != 0 && errno == ESRCH;
}

std::string errno_text(int err) {
    std::string s = std::strerror(err);
    return s + " (errno " + std::to_string(err) + ")";
}

}  // namespace

fs::path temp_path_for(const fs::path& target) {
    static std::atomic<unsigned long> counter{0};
    // At most 120 bytes of the target's name (names are limited to 255), cut at a UTF-8 boundary.
    std::string base = target.filename().string();
    if (base.size() > 120) {
        std::size_t cut = 120;
        while (cut > 0 && (static_cast<unsigned char>(base[cut]) & 0xC0) == 0x80) --cut;
        base.resize(cut);
    }
    std::string name(1, '.');
    name += base;
    name += kTag;
    name += std::to_string(static_cast<long>(::getpid()));
    name += '-';
    name += std::to_string(counter.fetch_add(1));
    name += '-';
    name += host_tag();
    return target.parent_path() / name;
}

std::optional<TempOwner> parse_temp_name(const std::string& filename) {
    if (filename.empty() || filename[0] != '.') return std::nullopt;
    const std::size_t at = filename.rfind(kTag);
    if (at == std::string::npos || at == 0) return std::nullopt;
    std::size_t p = at + std::strlen(kTag);
    auto digits = [&](long& out) {
        const std::size_t start = p;
        out = 0;
        while (p < filename.size() && filename[p] >= '0' && filename[p] <= '9' && p - start < 18)
            out = out * 10 + (filename[p++] - '0');
        return p > start && p < filename.size() && filename[p++] == '-';
    };
    long pid = 0, n = 0;
    if (!digits(pid) || !digits(n) || p >= filename.size()) return std::nullopt;
    return TempOwner{pid, filename.substr(p)};
}

std::size_t remove_stale_temps(const fs::path& folder) noexcept {
    std::size_t removed = 0;
    try {
        std::error_code ec;
        const long self = static_cast<long>(::getpid());
        for (fs::directory_iterator it(folder, ec), end; !ec && it != end; it.increment(ec)) {
            const auto owner = parse_temp_name(it->path().filename().string());
            if (!owner || owner->host != host_tag() || owner->pid == self || !process_is_dead(owner->pid)) continue;
            std::error_code rm;
            // remove_all does not follow a symlink: a link named like a temporary goes, not its target.
            if (fs::remove_all(it->path(), rm) > 0 && !rm) ++removed;
        }
    } catch (...) {
        // Cleaning is best effort: a folder that cannot be listed is the write's problem to report.
    }
    return removed;
}

void throw_write_error(const std::string& where, const fs::path& shown, int err, const char* step) {
    throw_error<IoError>(where, ": writing '", shown.string(), "' failed at ", step, ": ", errno_text(err),
                         "; expected a complete write. Nothing was replaced: a file that was there is unchanged");
}

void sync_path(const fs::path& path, const std::string& where, const fs::path& shown, bool folder) {
    const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC | (folder ? O_DIRECTORY : 0));
    if (fd < 0) throw_write_error(where, shown, errno, folder ? "opening the folder to sync it" : "opening it to sync it");
    int err = 0;
    // Some file systems cannot sync a folder (EINVAL): nothing more can be done there.
    if (::fsync(fd) != 0 && !(folder && errno == EINVAL)) err = errno;
    if (::close(fd) != 0 && err == 0 && !folder) err = errno;
    if (err) throw_write_error(where, shown, err, folder ? "fsync of the folder" : "fsync");
}

// ---------------------------------------------------------------- OutputFile

OutputFile::OutputFile(fs::path path, std::string where, fs::path shown)
    : m_path(std::move(path)), m_shown(std::move(shown)), m_where(std::move(where)) {
    // 0666 & ~umask, as any newly created file (mkstemp's 0600 would hide exports from others).
    m_fd = ::open(m_path.c_str(), O_RDWR | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
    if (m_fd < 0) {
        const int err = errno;
        m_kept = true;  // not ours: never remove it
        throw_error<IoError>(m_where, ": cannot create '", m_path.string(), "' for '", m_shown.string(), "': ",
                             errno_text(err), "; expected a writable folder");
    }
}

OutputFile::~OutputFile() {
    if (m_fd >= 0) ::close(m_fd);
    if (!m_kept) ::unlink(m_path.c_str());
}

void OutputFile::fail(int err, const char* step) const { throw_write_error(m_where, m_shown, err, step); }

std::size_t OutputFile::try_pwrite(const void* data, std::size_t bytes, std::uint64_t offset, int& err) noexcept {
    err = 0;
    const auto* p = static_cast<const unsigned char*>(data);
    std::size_t done = 0;
    while (done < bytes) {
        const ssize_t n = ::pwrite(m_fd, p + done, bytes - done, static_cast<off_t>(offset + done));
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) {
            err = n < 0 ? errno : EIO;
            break;
        }
        done += static_cast<std::size_t>(n);
    }
    return done;
}

std::size_t OutputFile::try_pread(void* data, std::size_t bytes, std::uint64_t offset) noexcept {
    auto* p = static_cast<unsigned char*>(data);
    std::size_t done = 0;
    while (done < bytes) {
        const ssize_t n = ::pread(m_fd, p + done, bytes - done, static_cast<off_t>(offset + done));
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) break;
        done += static_cast<std::size_t>(n);
    }
    return done;
}

void OutputFile::write(const void* data, std::size_t bytes) {
    int err = 0;
    const std::size_t done = try_pwrite(data, bytes, m_end, err);
    m_end += done;
    if (err) fail(err, "write");
}

void OutputFile::sync() {
    if (::fsync(m_fd) != 0) fail(errno, "fsync");
}

void OutputFile::sync_and_close() {
    sync();
    const int rc = ::close(m_fd);
    m_fd = -1;
    if (rc != 0) fail(errno, "close");
    m_kept = true;
}

int OutputFile::probe_write_errno() noexcept {
    struct stat st {};
    if (::fstat(m_fd, &st) != 0) return errno;
    const unsigned char zero = 0;
    int err = 0;
    if (try_pwrite(&zero, 1, static_cast<std::uint64_t>(st.st_size), err) == 1) {
        if (::ftruncate(m_fd, st.st_size) != 0) return errno;
        return 0;
    }
    return err ? err : EIO;
}

// ---------------------------------------------------------------- AtomicFile

namespace {
fs::path folder_of(const fs::path& target, const std::string& where) {
    const fs::path abs = fs::absolute(target);
    const fs::path dir = abs.parent_path();
    std::error_code ec;
    if (!fs::is_directory(dir, ec))
        throw_error<IoError>(where, ": folder '", dir.string(), "' of '", target.string(),
                             "' does not exist; expected an existing folder");
    return dir;
}
}  // namespace

AtomicFile::AtomicFile(const fs::path& target, std::string where)
    : m_target(target), m_file((static_cast<void>(remove_stale_temps(folder_of(target, where))), temp_path_for(fs::absolute(target))),
                               where, target) {}

void AtomicFile::commit() {
    m_file.sync_and_close();
    std::error_code ec;
    fs::rename(m_file.path(), m_target, ec);
    if (ec) {
        std::error_code rm;
        fs::remove(m_file.path(), rm);
        m_file.fail(ec.value(), "rename into place");
    }
    const fs::path dir = fs::absolute(m_target).parent_path();
    try {
        sync_path(dir, m_file.where(), m_target, true);
    } catch (const IoError&) {
        throw_error<IoError>(m_file.where(), ": '", m_target.string(), "' was written and renamed into place but its "
                             "folder could not be synced; expected a folder that can be fsync'd");
    }
}

void write_file_atomically(const fs::path& target, const std::string& bytes, const std::string& where) {
    AtomicFile file(target, where);
    file.file().write(bytes.data(), bytes.size());
    file.commit();
}

// ---------------------------------------------------------------- AtomicDir

AtomicDir::AtomicDir(const fs::path& target, std::string where) : m_target(fs::absolute(target)), m_where(std::move(where)) {
    remove_stale_temps(folder_of(m_target, m_where));
    m_tmp = temp_path_for(m_target);
    if (::mkdir(m_tmp.c_str(), 0777) != 0)
        throw_error<IoError>(m_where, ": cannot create a folder beside '", m_target.string(), "': ", errno_text(errno),
                             "; expected a writable parent folder");
}

AtomicDir::~AtomicDir() {
    if (m_done) return;
    std::error_code ec;
    fs::remove_all(m_tmp, ec);
}

void AtomicDir::commit(bool replace) {
    // Every file inside was fsync'd when it was closed; now the folders that name them.
    std::error_code ec;
    for (fs::recursive_directory_iterator it(m_tmp, ec), end; !ec && it != end; it.increment(ec))
        if (it->is_directory() && !it->is_symlink()) sync_path(it->path(), m_where, m_target, true);
    if (ec) throw_write_error(m_where, m_target, ec.value(), "listing the written folder");
    sync_path(m_tmp, m_where, m_target, true);
    const fs::path parent = m_target.parent_path();
    if (fs::exists(fs::symlink_status(m_target, ec))) {
        if (!replace)
            throw_error<IoError>(m_where, ": '", m_target.string(), "' appeared while writing; expected a new name");
        // The old folder moves aside (a temporary name, so a kill here leaves nothing unnamed).
        const fs::path aside = temp_path_for(m_target);
        fs::rename(m_target, aside, ec);
        if (ec) throw_write_error(m_where, m_target, ec.value(), "moving the old folder aside");
        fs::rename(m_tmp, m_target, ec);
        if (ec) {
            std::error_code back;
            fs::rename(aside, m_target, back);
            throw_write_error(m_where, m_target, ec.value(), "rename into place");
        }
        m_done = true;
        fs::remove_all(aside, ec);
    } else {
        fs::rename(m_tmp, m_target, ec);
        if (ec) throw_write_error(m_where, m_target, ec.value(), "rename into place");
        m_done = true;
    }
    sync_path(parent, m_where, m_target, true);
}

}  // namespace d2vr::detail
