// SPDX-License-Identifier: GPL-3.0-or-later
// The memory budget (see error.hpp): the smallest of what the machine, the cgroup, the rlimits
// and the user allow, less what is already in use where the kernel says so. Read afresh at each
// check (a few small /proc and /sys reads, against allocations of megabytes and more), so a limit
// changed at run time or memory freed by the host is seen.
#include <d2vr/error.hpp>

#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <limits>
#include <sstream>

namespace d2vr {

namespace {

std::atomic<double> g_memory_limit{0.0};

// Cgroup v1 reports "no limit" as a huge page-rounded number (2^63 - 4096 and the like).
constexpr double kUnlimited = 0x1p60;

std::string size_text(double bytes) {
    char buf[64];
    std::snprintf(buf, sizeof buf, std::abs(bytes) >= 100.0 * double(1 << 20) ? "%.1f MiB" : "%.3g MiB",
                  bytes / double(1 << 20));
    return buf;
}

bool read_text(const std::string& path, std::string& out) {
    std::ifstream f(path);
    if (!f) return false;
    std::ostringstream os;
    os << f.rdbuf();
    out = os.str();
    return true;
}

// A file holding one number ("max" or above kUnlimited: none); false when absent or unreadable.
bool read_number(const std::string& path, double& out) {
    std::string text;
    if (!read_text(path, text)) return false;
    char* end = nullptr;
    const double v = std::strtod(text.c_str(), &end);
    if (end == text.c_str() || !std::isfinite(v) || v < 0 || v >= kUnlimited) return false;
    out = v;
    return true;
}

// The value of "key value [kB]" in a /proc or memory.stat style file; -1 when absent.
double read_keyed(const std::string& text, const std::string& key, double unit) {
    std::istringstream is(text);
    std::string line;
    while (std::getline(is, line)) {
        if (line.compare(0, key.size(), key) != 0) continue;
        std::size_t i = key.size();
        if (i < line.size() && line[i] == ':') ++i;
        if (i >= line.size() || !std::isspace(static_cast<unsigned char>(line[i]))) continue;
        return std::strtod(line.c_str() + i, nullptr) * unit;
    }
    return -1.0;
}

// Every finite limit from `dir` up to `mount` (a child cgroup cannot use more than any ancestor).
void read_cgroup_chain(const std::string& mount, std::string rel, const char* limit_name, const char* usage_name,
                       const char* inactive_key, std::vector<SystemMemory::CgroupLimit>& out) {
    while (!rel.empty() && rel.back() == '/') rel.pop_back();
    for (;;) {
        const std::string dir = mount + rel;
        SystemMemory::CgroupLimit c;
        c.file = dir + "/" + limit_name;
        if (read_number(c.file, c.limit_bytes)) {
            double usage = 0.0;
            read_number(dir + "/" + usage_name, usage);
            std::string stat;
            const double inactive = read_text(dir + "/memory.stat", stat) ? read_keyed(stat, inactive_key, 1.0) : -1.0;
            c.used_bytes = std::max(0.0, usage - std::max(0.0, inactive));
            out.push_back(c);
        }
        if (rel.empty()) break;
        rel.erase(rel.rfind('/'));
    }
}

}  // namespace

SystemMemory read_system_memory(const std::string& root, bool with_rlimits) {
    SystemMemory s;
    std::string text;
    if (read_text(root + "/proc/meminfo", text)) {
        s.physical_bytes = read_keyed(text, "MemTotal", 1024.0);
        s.available_bytes = read_keyed(text, "MemAvailable", 1024.0);
    } else if (root.empty()) {
        const double pages = static_cast<double>(sysconf(_SC_PHYS_PAGES));
        const double page = static_cast<double>(sysconf(_SC_PAGE_SIZE));
        if (pages > 0 && page > 0) s.physical_bytes = pages * page;
    }
    if (read_text(root + "/proc/self/cgroup", text)) {
        // Lines "id:controllers:path": "0::/p" is the v2 hierarchy, a controller list naming
        // "memory" the v1 one. Paths are relative to the mount seen here (cgroup namespaces
        // show "/"), so the walk up stops at the mount.
        std::istringstream is(text);
        std::string line;
        while (std::getline(is, line)) {
            const auto a = line.find(':'), b = a == std::string::npos ? a : line.find(':', a + 1);
            if (b == std::string::npos) continue;
            const std::string controllers = line.substr(a + 1, b - a - 1), path = line.substr(b + 1);
            if (line.compare(0, a, "0") == 0 && controllers.empty()) {
                read_cgroup_chain(root + "/sys/fs/cgroup", path, "memory.max", "memory.current", "inactive_file",
                                  s.cgroup);
            } else {
                std::istringstream cs(controllers);
                std::string c;
                while (std::getline(cs, c, ','))
                    if (c == "memory")
                        read_cgroup_chain(root + "/sys/fs/cgroup/memory", path, "memory.limit_in_bytes",
                                          "memory.usage_in_bytes", "total_inactive_file", s.cgroup);
            }
        }
    }
    if (read_text(root + "/proc/self/status", text)) {
        s.vm_size_bytes = std::max(0.0, read_keyed(text, "VmSize", 1024.0));
        s.vm_data_bytes = std::max(0.0, read_keyed(text, "VmData", 1024.0));
    }
    if (with_rlimits) {
        rlimit r{};
        if (getrlimit(RLIMIT_AS, &r) == 0 && r.rlim_cur != RLIM_INFINITY) s.rlimit_as_bytes = double(r.rlim_cur);
        if (getrlimit(RLIMIT_DATA, &r) == 0 && r.rlim_cur != RLIM_INFINITY) s.rlimit_data_bytes = double(r.rlim_cur);
    }
    return s;
}

double parse_memory_size(const std::string& text, const char* where) {
    const char* p = text.c_str();
    char* end = nullptr;
    const double v = std::strtod(p, &end);
    std::string unit(end == p ? p : end);
    std::string trimmed;
    for (char c : unit)
        if (!std::isspace(static_cast<unsigned char>(c)))
            trimmed += static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    unit = trimmed;
    double scale = -1.0;
    if (unit.empty() || unit == "b") scale = 1.0;
    const char* prefixes = "kmgt";
    for (int i = 0; i < 4; ++i) {
        const std::string k(1, prefixes[i]);
        if (unit == k || unit == k + "b" || unit == k + "ib") scale = std::ldexp(1.0, 10 * (i + 1));
    }
    if (end == p || scale < 0 || !std::isfinite(v) || v < 0)
        throw_error<InvalidArgument>(where, ": '", text.substr(0, 40),
                                     "' is not a memory size; expected bytes or a number with K, M, G or T "
                                     "(powers of 1024), e.g. 4G; 0 = no limit");
    return v * scale;
}

void validate_memory_limit(const char* where, double limit_bytes) {
    if (!(limit_bytes >= 0.0) || std::isinf(limit_bytes))
        throw_error<InvalidArgument>(where, ": memory_limit_bytes is ", limit_bytes,
                                     "; expected a finite number >= 0 (0: no limit of its own)");
}

void set_memory_limit(double bytes) {
    validate_memory_limit("set_memory_limit", bytes);
    g_memory_limit.store(bytes);
}

double memory_limit() { return g_memory_limit.load(); }

MemoryBudget memory_budget(const SystemMemory& s, double limit_bytes) {
    validate_memory_limit("memory_budget", limit_bytes);
    MemoryBudget best{std::numeric_limits<double>::infinity(), ""};
    auto consider = [&](double bytes, const std::string& source) {
        bytes = std::max(0.0, bytes);
        if (bytes < best.bytes) best = {bytes, source};
    };
    // Half of physical memory: leaves room for the host (Blender) and a copy in flight.
    const double physical = s.physical_bytes > 0 ? s.physical_bytes : 8.0 * double(1ull << 30);
    consider(0.5 * physical, "half of physical memory (" + size_text(physical) +
                                 (s.physical_bytes > 0 ? ")" : " assumed: /proc/meminfo unreadable)"));
    if (s.available_bytes >= 0)
        consider(s.available_bytes, "the memory the kernel reports available (/proc/meminfo MemAvailable)");
    for (const auto& c : s.cgroup) {
        const bool v2 = c.file.size() >= 10 && c.file.compare(c.file.size() - 10, 10, "memory.max") == 0;
        consider(c.limit_bytes - c.used_bytes, std::string(v2 ? "cgroup v2 " : "cgroup v1 ") + c.file + " (" +
                                                   size_text(c.limit_bytes) + " limit, " + size_text(c.used_bytes) +
                                                   " in use)");
    }
    if (s.rlimit_as_bytes >= 0)
        consider(s.rlimit_as_bytes - s.vm_size_bytes, "RLIMIT_AS (" + size_text(s.rlimit_as_bytes) + " limit, " +
                                                          size_text(s.vm_size_bytes) + " of address space in use)");
    if (s.rlimit_data_bytes >= 0)
        consider(s.rlimit_data_bytes - s.vm_data_bytes, "RLIMIT_DATA (" + size_text(s.rlimit_data_bytes) +
                                                            " limit, " + size_text(s.vm_data_bytes) + " in use)");
    if (const char* env = std::getenv("D2VR_MEMORY_LIMIT"); env && *env) {
        const double v = parse_memory_size(env, "D2VR_MEMORY_LIMIT");
        if (v > 0) consider(v, std::string("D2VR_MEMORY_LIMIT=") + env);
    }
    if (const double g = memory_limit(); g > 0) consider(g, "d2vr.set_memory_limit(" + size_text(g) + ")");
    if (limit_bytes > 0) consider(limit_bytes, "the caller's memory_limit_bytes");
    return best;
}

MemoryBudget memory_budget(double limit_bytes) { return memory_budget(read_system_memory(), limit_bytes); }

void check_allocation(const char* where, double bytes, double limit_bytes) {
    check_allocation(where, {{"", bytes}}, limit_bytes);
}

void check_allocation(const char* where, std::initializer_list<MemoryPart> parts, double limit_bytes) {
    double total = 0.0;
    std::string items;
    for (const MemoryPart& p : parts) {
        total += p.bytes;
        // Parts not held this time (0 bytes) are not listed.
        if (*p.what && p.bytes != 0.0) items += (items.empty() ? "" : ", ") + std::string(p.what) + " " + size_text(p.bytes);
    }
    const MemoryBudget b = memory_budget(limit_bytes);
    if (!(total >= 0.0) || total > b.bytes)
        throw_error<ResourceError>(where, ": allocation of ", size_text(total),
                                   items.empty() ? "" : " (" + items + ")", " refused; expected at most ", size_text(b.bytes), ", the memory budget from ", b.source,
                                   ". Crop or bin the data, or free memory");
}

}  // namespace d2vr
