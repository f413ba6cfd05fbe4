// SPDX-License-Identifier: GPL-3.0-or-later
// Ramp filtering throughput: views of N x N (rows x columns) filtered per second, with and
// without the spectral derivative dQ/du. items_per_second = views per second.
// The output (views * rows * pitch floats, twice with the derivative) is tens of MB: glibc would
// return it to the OS after each iteration and the next one would pay a page fault per 4 KiB,
// which on this kind of sandboxed machine costs ~30 us each (~270 ms for 34 MB) and swamps the
// filter itself. main() tells malloc to keep freed memory, so the loop measures filtering; the
// first-touch cost of the output is a one-off per data set in real use.
#include <d2vr/filter.hpp>
#include <d2vr/projection_set.hpp>

#include <benchmark/benchmark.h>
#include <malloc.h>

#include <numbers>
#include <random>
#include <vector>

namespace {

d2vr::ProjectionSet make_set(std::size_t views, std::size_t n) {
    std::vector<float> data(views * n * n);
    std::mt19937 rng(7);
    std::uniform_real_distribution<float> u(0.0f, 3.0f);
    for (auto& x : data) x = u(rng);
    d2vr::ParallelGeometry g;
    for (std::size_t i = 0; i < views; ++i) g.angles_rad.push_back(std::numbers::pi * double(i) / double(views));
    return d2vr::ProjectionSet(std::move(data), views, n, n, g);
}

void BM_FilterProjections(benchmark::State& state) {
    const auto n = static_cast<std::size_t>(state.range(0));
    const bool derivative = state.range(1) != 0;
    const std::size_t views = 16;
    const d2vr::ProjectionSet set = make_set(views, n);
    d2vr::FilterOptions opt;
    opt.window = d2vr::FilterWindow::hamming;
    opt.derivative_u = derivative;
    benchmark::DoNotOptimize(d2vr::filter_projections(set, opt));  // plans made outside the timing
    for (auto _ : state) {
        d2vr::FilteredProjections fp = d2vr::filter_projections(set, opt);
        benchmark::DoNotOptimize(fp.q.data());
    }
    state.SetItemsProcessed(static_cast<int64_t>(state.iterations() * views));
    state.counters["n_fft"] = double(d2vr::filter_fft_size(n + opt.apron));
    state.SetLabel(derivative ? "q + dq_du" : "q");
}

BENCHMARK(BM_FilterProjections)
    ->ArgNames({"size", "deriv"})
    ->ArgsProduct({{128, 256, 512}, {0, 1}})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

}  // namespace

int main(int argc, char** argv) {
    mallopt(M_MMAP_THRESHOLD, 1 << 30);  // large blocks from the heap, not fresh mmaps
    mallopt(M_TRIM_THRESHOLD, 1 << 30);  // and freed heap memory kept for the next iteration
    benchmark::Initialize(&argc, argv);
    if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
    benchmark::RunSpecifiedBenchmarks();
    benchmark::Shutdown();
    return 0;
}
