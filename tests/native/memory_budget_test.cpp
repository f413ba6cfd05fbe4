// SPDX-License-Identifier: GPL-3.0-or-later
// The memory budget (error.hpp): cgroup files read from a fake tree, the smallest source wins, the
// ProjectionField build checks the sum of what it will hold once.
#include "test_util.hpp"
#include <d2vr/error.hpp>
#include <d2vr/projection_field.hpp>
#include <d2vr/scanner.hpp>

#include <gtest/gtest.h>

#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <memory>
#include <string>

namespace {

namespace fs = std::filesystem;

constexpr double kMiB = 1024.0 * 1024.0;

/// A fake root with proc/ and sys/fs/cgroup/ files, removed at the end.
struct FakeRoot {
    fs::path root;
    FakeRoot() {
        root = fs::temp_directory_path() / ("d2vr_budget_" + std::to_string(::getpid()) + "_" +
                                            ::testing::UnitTest::GetInstance()->current_test_info()->name());
        fs::remove_all(root);
        fs::create_directories(root);
    }
    ~FakeRoot() { fs::remove_all(root); }
    void write(const std::string& rel, const std::string& text) const {
        const fs::path p = root / rel;
        fs::create_directories(p.parent_path());
        std::ofstream(p) << text;
    }
    std::string str() const { return root.string(); }
};

}  // namespace

using d2vr_test::LimitGuard;
using d2vr_test::message_of;

TEST(MemoryBudget, CgroupV2LimitOfTheOwnCgroupLessItsUsage) {
    FakeRoot r;
    r.write("proc/meminfo", "MemTotal:       16777216 kB\nMemAvailable:   12582912 kB\n");  // 16 GiB, 12 GiB
    r.write("proc/self/cgroup", "0::/user.slice/job\n");
    r.write("sys/fs/cgroup/user.slice/job/memory.max", "3221225472\n");  // 3 GiB
    r.write("sys/fs/cgroup/user.slice/job/memory.current", "1073741824\n");  // 1 GiB charged...
    r.write("sys/fs/cgroup/user.slice/job/memory.stat", "anon 805306368\ninactive_file 268435456\n");  // ...256 MiB cache
    r.write("sys/fs/cgroup/user.slice/memory.max", "max\n");
    const d2vr::SystemMemory s = d2vr::read_system_memory(r.str(), false);
    ASSERT_EQ(s.cgroup.size(), 1u);
    EXPECT_EQ(s.cgroup[0].limit_bytes, 3.0 * 1024 * kMiB);
    EXPECT_EQ(s.cgroup[0].used_bytes, 768.0 * kMiB);  // usage less the reclaimable inactive cache
    const d2vr::MemoryBudget b = d2vr::memory_budget(s);
    EXPECT_EQ(b.bytes, (3.0 * 1024 - 768.0) * kMiB);
    EXPECT_NE(b.source.find("cgroup v2"), std::string::npos) << b.source;
    EXPECT_NE(b.source.find("user.slice/job/memory.max"), std::string::npos) << b.source;
}

TEST(MemoryBudget, CgroupV1AncestorLimitAndHugeUnlimitedValue) {
    FakeRoot r;
    r.write("proc/meminfo", "MemTotal:       16777216 kB\nMemAvailable:   12582912 kB\n");
    r.write("proc/self/cgroup", "5:cpu,cpuacct:/x\n4:memory:/a/b\n0::/\n");
    r.write("sys/fs/cgroup/memory/a/b/memory.limit_in_bytes", "9223372036854771712\n");  // v1 "no limit"
    r.write("sys/fs/cgroup/memory/a/memory.limit_in_bytes", "2147483648\n");           // 2 GiB on the parent
    r.write("sys/fs/cgroup/memory/a/memory.usage_in_bytes", "536870912\n");
    r.write("sys/fs/cgroup/memory/a/memory.stat", "cache 0\ntotal_inactive_file 0\n");
    const d2vr::MemoryBudget b = d2vr::memory_budget(d2vr::read_system_memory(r.str(), false));
    EXPECT_EQ(b.bytes, 1536.0 * kMiB);
    EXPECT_NE(b.source.find("cgroup v1"), std::string::npos) << b.source;
    EXPECT_NE(b.source.find("memory/a/memory.limit_in_bytes"), std::string::npos) << b.source;
}

TEST(MemoryBudget, NoCgroupLimitFallsBackToMemoryAndRlimits) {
    FakeRoot r;
    r.write("proc/meminfo", "MemTotal:       4194304 kB\nMemAvailable:   3145728 kB\n");  // 4 GiB, 3 GiB
    r.write("proc/self/cgroup", "0::/\n");
    r.write("sys/fs/cgroup/memory.max", "max\n");
    d2vr::SystemMemory s = d2vr::read_system_memory(r.str(), false);
    EXPECT_TRUE(s.cgroup.empty());
    d2vr::MemoryBudget b = d2vr::memory_budget(s);
    EXPECT_EQ(b.bytes, 2048.0 * kMiB);  // half of 4 GiB < 3 GiB available
    EXPECT_NE(b.source.find("half of physical memory"), std::string::npos) << b.source;
    s.rlimit_as_bytes = 1024.0 * kMiB;
    s.vm_size_bytes = 600.0 * kMiB;
    b = d2vr::memory_budget(s);
    EXPECT_EQ(b.bytes, 424.0 * kMiB);
    EXPECT_NE(b.source.find("RLIMIT_AS"), std::string::npos) << b.source;
}

TEST(MemoryBudget, UserLimitsAndTheirValidation) {
    LimitGuard guard;
    d2vr::SystemMemory s;
    s.physical_bytes = 64.0 * 1024 * kMiB;
    ::setenv("D2VR_MEMORY_LIMIT", "1.5G", 1);
    EXPECT_EQ(d2vr::memory_budget(s).bytes, 1536.0 * kMiB);
    EXPECT_NE(d2vr::memory_budget(s).source.find("D2VR_MEMORY_LIMIT=1.5G"), std::string::npos);
    d2vr::set_memory_limit(100.0 * kMiB);
    EXPECT_EQ(d2vr::memory_budget(s).bytes, 100.0 * kMiB);
    EXPECT_EQ(d2vr::memory_budget(s, 10.0 * kMiB).bytes, 10.0 * kMiB);
    ::setenv("D2VR_MEMORY_LIMIT", "lots", 1);
    EXPECT_THROW(d2vr::memory_budget(s), d2vr::InvalidArgument);
    ::unsetenv("D2VR_MEMORY_LIMIT");
    EXPECT_THROW(d2vr::set_memory_limit(std::nan("")), d2vr::InvalidArgument);
    EXPECT_THROW(d2vr::set_memory_limit(-1.0), d2vr::InvalidArgument);
    EXPECT_THROW(d2vr::memory_budget(s, std::nan("")), d2vr::InvalidArgument);
    EXPECT_THROW(d2vr::memory_budget(s, -5.0), d2vr::InvalidArgument);
    EXPECT_THROW(d2vr::check_allocation("x", 1.0, std::numeric_limits<double>::quiet_NaN()), d2vr::InvalidArgument);
    EXPECT_EQ(d2vr::parse_memory_size("512 MiB", "t"), 512.0 * kMiB);
    EXPECT_EQ(d2vr::parse_memory_size("2048", "t"), 2048.0);
    EXPECT_EQ(d2vr::parse_memory_size("1t", "t"), 1024.0 * 1024 * kMiB);
}

TEST(MemoryBudget, ProjectionFieldChecksTheSumOfWhatItHoldsOnce) {
    LimitGuard guard;
    // 32 views of 16 x 64: the set is 128 KiB; the field holds the filtered rows (16 x 72 per view:
    // 144 KiB), the tables ((16 + 6) x 72: 198 KiB) and clip_ray's coefficients (8 doubles a view:
    // 2 KiB), 344 KiB in all, plus a copy of the set (128 KiB, 472 KiB in all) only where it keeps
    // one: spectral gradients made on demand from a set it does not share. Each part alone fits
    // 300 KiB; only the sum is refused.
    d2vr::ScanOptions o;
    o.rows = 16;
    o.cols = 64;
    d2vr::GaussianPhantom blob({{{0.0, 0.0, 0.0}, 0.3, 1.0}}, d2vr::Aabb{{-1, -1, -1}, {1, 1, 1}});
    const d2vr::ProjectionSet set = d2vr::scan(blob, d2vr::uniform_geometry(32, 16, 64, 1.0, -1.0, 1.0), o);
    d2vr::ProjectionFieldOptions spectral;
    spectral.gradient = d2vr::GradientMethod::spectral;
    d2vr::set_memory_limit(300.0 * 1024);
    std::string msg = message_of([&] { d2vr::ProjectionField f(set); });
    EXPECT_NE(msg.find("ProjectionField: allocation of 0.336 MiB (filtered projections 0.141 MiB, sampling tables "
                       "0.193 MiB, clip coefficients 0.00195 MiB)"),
              std::string::npos)
        << msg;
    EXPECT_NE(msg.find("expected at most 0.293 MiB"), std::string::npos) << msg;
    EXPECT_NE(msg.find("d2vr.set_memory_limit"), std::string::npos) << msg;
    EXPECT_THROW(d2vr::ProjectionField f(set), d2vr::ResourceError);

    // 400 KiB: the finite-difference field fits (it keeps no copy), the spectral one copying the
    // set does not, the spectral one sharing it does.
    d2vr::set_memory_limit(400.0 * 1024);
    msg = message_of([&] { d2vr::ProjectionField f(set, spectral); });
    EXPECT_NE(msg.find("ProjectionField: allocation of 0.461 MiB (retained set copy 0.125 MiB, filtered "
                       "projections 0.141 MiB, sampling tables 0.193 MiB, clip coefficients 0.00195 MiB)"),
              std::string::npos)
        << msg;
    const d2vr::ProjectionField fd(set);
    EXPECT_FALSE(fd.retains_set());
    const std::size_t tables = 32 * (16 + 6) * 72 * sizeof(float) + 32 * 8 * sizeof(double);  // + clip
    EXPECT_EQ(fd.memory_bytes(), tables);
    auto shared = std::make_shared<const d2vr::ProjectionSet>(set);
    const d2vr::ProjectionField sp(shared, spectral);
    EXPECT_TRUE(sp.retains_set());
    EXPECT_EQ(shared.use_count(), 2);  // shared, not copied
    EXPECT_EQ(sp.memory_bytes(), tables);
    d2vr::set_memory_limit(600.0 * 1024);
    const d2vr::ProjectionField copied(set, spectral);
    EXPECT_TRUE(copied.retains_set());
    EXPECT_EQ(copied.memory_bytes(), tables + set.data().size() * sizeof(float));
    // Gradients made on demand from the shared set equal those from the copy.
    const float p[6] = {0.1f, -0.2f, 0.3f, -0.25f, 0.05f, -0.4f};
    float ga[6], gb[6];
    sp.gradients(p, 2, ga);
    copied.gradients(p, 2, gb);
    for (int k = 0; k < 6; ++k) EXPECT_EQ(ga[k], gb[k]);
}
