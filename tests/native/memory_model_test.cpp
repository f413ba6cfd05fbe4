// SPDX-License-Identifier: GPL-3.0-or-later
// The memory model (ProjectionField::estimate_bytes, docs/memory_model.md): it predicts what a
// field holds (memory_bytes) for every configuration, and a budget below its build figure is
// refused with a ResourceError naming both numbers before anything large is allocated (this file
// replaces the global operator new to count large allocations while armed).
#include "test_util.hpp"
#include <d2vr/error.hpp>
#include <d2vr/minmax_octree.hpp>
#include <d2vr/phantom.hpp>
#include <d2vr/projection_field.hpp>
#include <d2vr/render_context.hpp>
#include <d2vr/scanner.hpp>

#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <new>
#include <string>

namespace {
std::atomic<bool> g_armed{false};
std::atomic<std::size_t> g_largest{0};  // largest single allocation while armed
}  // namespace

// Counting forwarders to malloc/free (the array, sized and nothrow forms of libstdc++ call these).
void* operator new(std::size_t n) {
    if (g_armed.load(std::memory_order_relaxed)) {
        std::size_t prev = g_largest.load();
        while (n > prev && !g_largest.compare_exchange_weak(prev, n)) {}
    }
    if (void* p = std::malloc(n ? n : 1)) return p;
    throw std::bad_alloc();
}
void operator delete(void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }

using namespace d2vr;
using d2vr_test::LimitGuard;
using d2vr_test::message_of;

namespace {

// error.cpp's size_text: the figure as the message prints it.
std::string mib(double bytes) {
    char buf[64];
    std::snprintf(buf, sizeof buf, bytes >= 100.0 * double(1 << 20) ? "%.1f MiB" : "%.3g MiB", bytes / double(1 << 20));
    return buf;
}

ProjectionSet blob_set(std::size_t views, std::size_t rows, std::size_t cols) {
    ScanOptions o;
    o.rows = rows;
    o.cols = cols;
    return scan(GaussianPhantom({{{0.1, 0.0, 0.0}, 0.3, 1.0}}, Aabb{{-1, -1, -1}, {1, 1, 1}}),
                uniform_geometry(views, rows, cols, 1.0, -1.0, 1.0), o);
}

}  // namespace

TEST(MemoryModel, EstimatePredictsWhatTheFieldHolds) {
    const auto set = std::make_shared<const ProjectionSet>(blob_set(20, 12, 30));
    for (TableStorage st : {TableStorage::float32, TableStorage::float16})
        for (GradientMethod g : {GradientMethod::finite_difference, GradientMethod::spectral})
            for (bool now : {false, true})
                for (bool shared : {false, true}) {
                    ProjectionFieldOptions o;
                    o.storage = st;
                    o.gradient = g;
                    o.with_gradients = now;
                    o.interpolation = Interpolation::catmull_rom;
                    const ProjectionFieldBytes b = ProjectionField::estimate_bytes(*set, o, shared);
                    const ProjectionField f = shared ? ProjectionField(set, o) : ProjectionField(*set, o);
                    const std::string what = to_string(st) + " " + to_string(g) + (now ? " now" : "") +
                                             (shared ? " shared" : "");
                    // Tables per the formula: views (rows + 6)(cols + 2 apron) e bytes (+ 2 halves of pad).
                    EXPECT_DOUBLE_EQ(b.tables, st == TableStorage::float16 ? 20.0 * 18 * 38 * 2 + 4 : 20.0 * 18 * 38 * 4)
                        << what;
                    const double derivative_later = g == GradientMethod::spectral && !now ? b.derivative_tables : 0.0;
                    EXPECT_DOUBLE_EQ(double(f.memory_bytes()), b.held() - derivative_later) << what;
                    f.ensure_gradients();  // the retained copy stays (the set is read once more if asked)
                    EXPECT_DOUBLE_EQ(double(f.memory_bytes()), b.held()) << what;
                    EXPECT_DOUBLE_EQ(b.per_view_held, b.held() / 20.0);
                }
}

TEST(MemoryModel, BudgetBelowTheFigureIsRefusedBeforeAllocating) {
    LimitGuard guard;
    // 64 views of 64 x 96: tables 64 x 70 x 104 floats (1.78 MiB), the largest allocation a build
    // makes; a refusal must come before it (the largest allocation seen stays under a tenth).
    const ProjectionSet set = blob_set(64, 64, 96);
    for (TableStorage st : {TableStorage::float32, TableStorage::float16}) {
        ProjectionFieldOptions o;
        o.storage = st;
        const ProjectionFieldBytes b = ProjectionField::estimate_bytes(set, o, false);
        const double figure = b.build_peak(false), budget = std::floor(figure * 0.9);
        set_memory_limit(budget);
        g_largest = 0;
        g_armed = true;
        std::string msg;
        try {
            const ProjectionField f(set, o);
        } catch (const ResourceError& e) {
            msg = e.what();
        }
        g_armed = false;
        ASSERT_FALSE(msg.empty()) << "no ResourceError for " << to_string(st);
        EXPECT_NE(msg.find("allocation of " + mib(figure)), std::string::npos) << msg;
        EXPECT_NE(msg.find("expected at most " + mib(budget)), std::string::npos) << msg;
        EXPECT_NE(msg.find("set_memory_limit"), std::string::npos) << msg;
        EXPECT_LT(double(g_largest.load()), 0.1 * b.tables) << "allocated before the check";
        // At the figure itself the build goes through (the check is not stricter than the model).
        set_memory_limit(figure + 1.0);
        g_largest = 0;
        g_armed = true;
        {
            const ProjectionField f(set, o);
        }
        g_armed = false;
        EXPECT_GE(double(g_largest.load()), b.tables) << "the counter saw the tables";
    }
}

TEST(MemoryModel, ShapeAndSetFormsAgree) {
    const ProjectionSet set = blob_set(8, 6, 10);
    ProjectionFieldOptions o;
    o.gradient = GradientMethod::spectral;
    const auto a = ProjectionField::estimate_bytes(set, o, false);
    const auto b = ProjectionField::estimate_bytes(8, 6, 10, o, false, false);
    EXPECT_EQ(a.held(), b.held());
    EXPECT_EQ(a.build_peak(false), b.build_peak(false));
    o.filter.apron = 2;
    EXPECT_NE(message_of([&] { ProjectionField::estimate_bytes(set, o); }).find("apron is 2"), std::string::npos);
}

TEST(MemoryModel, OctreeEstimateIsWhatItHolds) {
    const ProjectionField f(blob_set(16, 16, 16));
    for (int depth : {1, 3, 5}) {
        const MinMaxOctree t = MinMaxOctree::build(f, depth);
        const MinMaxOctree::Bytes b = MinMaxOctree::estimate_bytes(depth);
        EXPECT_EQ(double(t.memory_bytes()), b.held) << depth;
        EXPECT_EQ(b.leaf_bounds, 8.0 * std::ldexp(1.0, 3 * depth));
    }
    LimitGuard guard;
    set_memory_limit(MinMaxOctree::estimate_bytes(6).build_peak() - 1.0);
    const std::string msg = message_of([&] { MinMaxOctree::build(f, 6); });
    EXPECT_NE(msg.find("MinMaxOctree.build: allocation of " + mib(MinMaxOctree::estimate_bytes(6).build_peak())),
              std::string::npos)
        << msg;
}

TEST(MemoryModel, RenderContextCountsItsOctrees) {
    const ProjectionField f(blob_set(16, 16, 16));
    RenderContext ctx(f);
    EXPECT_EQ(ctx.memory_bytes(), 0u);
    ctx.octree(3);
    ctx.octree(4);
    EXPECT_EQ(double(ctx.memory_bytes()),
              MinMaxOctree::estimate_bytes(3).held + MinMaxOctree::estimate_bytes(4).held);
}
