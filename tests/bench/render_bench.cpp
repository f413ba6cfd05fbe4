// SPDX-License-Identifier: GPL-3.0-or-later
// Renderer benchmarks (not tests): the seed's scene, Marschner-Lobb (f_M = 6, alpha = 0.25) scanned
// with 128 views of 128 x 128 (detector over [-1.1, 1.1] mm), rendered into 256 x 256. Frame time per mode with and without the
// octree (the octree is per-field data, built once and timed on its own), D2VR against grid DVR
// (128^3 FBP, reconstruction timed on its own) at equal image size, projection look-ups per second.
// Run: build/tests/bench/render_bench --benchmark_repetitions=7 --benchmark_enable_random_interleaving=true
//        --benchmark_report_aggregates_only=true   (medians are what the report quotes; interleaving
//        spreads the load of a shared machine over all benchmarks alike)
#include <d2vr/device_renderer.hpp>
#include <d2vr/grid_field.hpp>
#include <d2vr/minmax_octree.hpp>
#include <d2vr/phantom.hpp>
#include <d2vr/projection_field.hpp>
#include <d2vr/render_context.hpp>
#include <d2vr/renderer.hpp>
#include <d2vr/scanner.hpp>

#include <benchmark/benchmark.h>

#include <sys/resource.h>

#include <chrono>
#include <memory>

using namespace d2vr;

namespace {

// CPU seconds of the whole process (all threads): on a shared machine the wall time swings with
// other people's load, the CPU time much less; cpu_s / 2 is the 2-core wall time of an idle machine.
double process_cpu_s() {
    rusage u{};
    getrusage(RUSAGE_SELF, &u);
    return double(u.ru_utime.tv_sec + u.ru_stime.tv_sec) + 1e-6 * double(u.ru_utime.tv_usec + u.ru_stime.tv_usec);
}

struct Scene {
    std::unique_ptr<ProjectionSet> set;
    std::unique_ptr<ProjectionField> d2vr;
    std::unique_ptr<GridField> grid;
    std::unique_ptr<MinMaxOctree> d2vr_tree, grid_tree, d2vr_tight, d2vr_no_stages;
    Camera camera;
    double scan_s = 0, grid_s = 0;
};

Scene& scene() {
    static Scene s = [] {
        Scene x;
        const MarschnerLobb ml;
        ScanOptions so;
        so.rows = so.cols = 128;
        auto t0 = std::chrono::steady_clock::now();
        // The detector covers [-1.1, 1.1] mm (as samples/render.py scans): the phantom's cylinder wall
        // at r = 1 then lies inside the field's domain and shows as a surface.
        x.set = std::make_unique<ProjectionSet>(scan(ml, uniform_geometry(128, 128, 128, 1.1, -1.1, 1.1), so));
        x.scan_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        ProjectionFieldOptions po;
        po.interpolation = Interpolation::linear;
        x.d2vr = std::make_unique<ProjectionField>(*x.set, po);
        x.d2vr->ensure_gradients();
        x.grid = std::make_unique<GridField>(GridField::reconstruct(*x.d2vr, {128, 128, 128}, x.d2vr->bounds()));
        x.grid_s = x.grid->reconstruction_seconds();
        x.d2vr_tree = std::make_unique<MinMaxOctree>(MinMaxOctree::build(*x.d2vr));
        x.d2vr_tight = std::make_unique<MinMaxOctree>(x.d2vr_tree->tightened(*x.d2vr));
        x.d2vr_no_stages = std::make_unique<MinMaxOctree>(MinMaxOctree::build(*x.d2vr, 0, {}, false));
        x.grid_tree = std::make_unique<MinMaxOctree>(MinMaxOctree::build(*x.grid));
        // The cylinder r <= 1, |z| <= 1 fills the view: frame the sphere around it (radius sqrt 2),
        // the box [-0.82, 0.82]^3 (whose bounding sphere has radius 0.82 sqrt 3 = 1.42).
        const Aabb view{{-0.82, -0.82, -0.82}, {0.82, 0.82, 0.82}};
        x.camera = Camera::frame_box(view, 0.6, 0.45, 256, 256, CameraType::perspective, 50.0, 1.0);
        return x;
    }();
    return s;
}

TransferFunction ml_transfer() {
    // Transparent below 0.4, then a ramp to 20 / mm at 0.6 (opaque in ~0.25 mm), warm to white.
    return TransferFunction::from_points({{0.0, {0, 0, 0, 0}},
                                          {0.4, {0.8f, 0.3f, 0.1f, 0}},
                                          {0.5, {1.0f, 0.7f, 0.3f, 8}},
                                          {0.6, {1, 1, 1, 20}},
                                          {1.0, {1, 1, 1, 20}}},
                                         256, OpacityUnit::extinction, 1.0, 0.0, 1.0);
}

RenderSettings settings_for(RenderMode mode, bool octree) {
    RenderSettings s;
    s.mode = mode;
    s.iso_value = 0.5;
    s.transfer = ml_transfer();
    s.culling = octree ? CullingPolicy::on : CullingPolicy::off;
    return s;
}

// Arg octree: 0 none, 1 the built tree, 2 (D2VR) the tree tightened as a RenderContext does
// after kTightenAfter reusing renders, 3 (D2VR) the built tree without view stages (no sign tests;
// iso and DVR).
void run(benchmark::State& state, const Field& field, const MinMaxOctree* tree, RenderMode mode) {
    const bool octree = state.range(0) != 0;
    if (state.range(0) == 2) tree = scene().d2vr_tight.get();
    if (state.range(0) == 3) tree = scene().d2vr_no_stages.get();
    const RenderSettings s = settings_for(mode, octree);
    RenderStats st;
    double render_s = 0;
    const double cpu0 = process_cpu_s();
    for (auto _ : state) {
        const RenderImage img = render(field, scene().camera, s, &st, {}, nullptr, octree ? tree : nullptr);
        benchmark::DoNotOptimize(img.rgba.data());
        render_s += st.stage("render")->seconds;
    }
    const double n = double(state.iterations());
    state.counters["frame_s"] = render_s / n;
    state.counters["cpu_s"] = (process_cpu_s() - cpu0) / n;
    state.counters["samples"] = double(st.samples);
    state.counters["lookups_per_s"] = st.projection_lookups / (render_s / n);
    state.counters["samples_per_s"] = double(st.samples) / (render_s / n);
    state.counters["cells_culled"] = double(st.cells_culled);
    state.counters["early_terms"] = double(st.early_terminations);
    // Where the samples go (the look-ups are samples x views): marching, iso refinement and the
    // gradient evaluations of shading, per ray in the domain.
    state.counters["refine"] = double(st.refinement_samples);
    state.counters["grads"] = double(st.gradient_evaluations);
    state.counters["boundary"] = double(st.boundary_samples);
    state.counters["hits"] = double(st.iso_hits);
    state.counters["rays_in"] = double(st.rays_in_domain);
}

void BM_D2vrIso(benchmark::State& s) { run(s, *scene().d2vr, scene().d2vr_tree.get(), RenderMode::isosurface); }
void BM_D2vrDvr(benchmark::State& s) { run(s, *scene().d2vr, scene().d2vr_tree.get(), RenderMode::dvr); }
// DVR with a grey ramp (extinction rising from 0 at 0 to 20 / mm at 1): no range of it is
// transparent or constant but its first entry, so the sign tests can decide almost nothing.
void BM_D2vrDvrRamp(benchmark::State& state) {
    const MinMaxOctree* tree = state.range(0) == 3 ? scene().d2vr_no_stages.get() : scene().d2vr_tree.get();
    RenderSettings s = settings_for(RenderMode::dvr, true);
    s.transfer = TransferFunction(0.0, 1.0, 20.0);
    RenderStats st;
    double render_s = 0;
    for (auto _ : state) {
        const RenderImage img = render(*scene().d2vr, scene().camera, s, &st, {}, nullptr, tree);
        benchmark::DoNotOptimize(img.rgba.data());
        render_s += st.stage("render")->seconds;
    }
    state.counters["frame_s"] = render_s / double(state.iterations());
    state.counters["samples"] = double(st.samples);
    state.counters["sided"] = double(st.sign_test_samples);
}
void BM_D2vrMip(benchmark::State& s) { run(s, *scene().d2vr, scene().d2vr_tree.get(), RenderMode::mip); }
void BM_D2vrDrr(benchmark::State& s) { run(s, *scene().d2vr, nullptr, RenderMode::drr); }
void BM_GridIso(benchmark::State& s) { run(s, *scene().grid, scene().grid_tree.get(), RenderMode::isosurface); }
void BM_GridDvr(benchmark::State& s) { run(s, *scene().grid, scene().grid_tree.get(), RenderMode::dvr); }

// Pixel-stride frames (RenderSettings.pixel_stride, octree on): args mode (0 iso, 1 DVR, 2 MIP),
// stride, 1 / refine_threshold (0: refine none). Counters: the frame, the share of pixels cast, and
// the error against the full frame (RMS and max over pixels and RGBA channels).
// A benchmark's "mode" argument.
constexpr RenderMode kArgModes[3] = {RenderMode::isosurface, RenderMode::dvr, RenderMode::mip};

void BM_D2vrStride(benchmark::State& state) {
    const RenderMode mode = kArgModes[state.range(0)];
    RenderSettings s = settings_for(mode, true);
    const RenderImage full = render(*scene().d2vr, scene().camera, s, nullptr, {}, nullptr, scene().d2vr_tree.get());
    s.pixel_stride = std::size_t(state.range(1));
    s.refine_threshold = state.range(2) > 0 ? 1.0 / double(state.range(2)) : -1.0;
    RenderStats st;
    RenderImage img;
    double render_s = 0;
    const double cpu0 = process_cpu_s();
    for (auto _ : state) {
        img = render(*scene().d2vr, scene().camera, s, &st, {}, nullptr, scene().d2vr_tree.get());
        benchmark::DoNotOptimize(img.rgba.data());
        render_s += st.stage("render")->seconds;
    }
    double sq = 0, mx = 0;
    for (std::size_t k = 0; k < img.rgba.size(); ++k) {
        const double d = std::abs(double(img.rgba[k]) - double(full.rgba[k]));
        sq += d * d;
        mx = std::max(mx, d);
    }
    const double n = double(state.iterations());
    state.counters["frame_s"] = render_s / n;
    state.counters["cpu_s"] = (process_cpu_s() - cpu0) / n;
    state.counters["cast"] = double(st.rays) / double(img.width * img.height);
    state.counters["rms"] = std::sqrt(sq / double(img.rgba.size()));
    state.counters["max_err"] = mx;
    state.counters["samples"] = double(st.samples);
}

// The optional GPU backend's pixel kernel (device_renderer.hpp: brute force, every sample on the
// ray grid, no octree) on arg target (0 the CPU, TBB over pixels; 1 CUDA, skipped without a GPU)
// per mode (arg mode: kArgModes), the scene's settings without culling. Counters: the whole call
// and the kernel alone (CUDA: between events, transfers excluded).
void BM_DeviceKernel(benchmark::State& state) {
    const DeviceTarget target = state.range(0) == 0 ? DeviceTarget::host : DeviceTarget::cuda;
    if (target == DeviceTarget::cuda && !DeviceRenderer::cuda_available()) {
        state.SkipWithError(DeviceRenderer::cuda_unavailable_reason().c_str());
        return;
    }
    static std::unique_ptr<DeviceRenderer> devices[2];
    auto& dev = devices[state.range(0)];
    if (!dev) dev = std::make_unique<DeviceRenderer>(*scene().d2vr, target);
    const RenderSettings s = settings_for(kArgModes[state.range(1)], false);
    DeviceRenderTiming t;
    double frame_s = 0, kernel_s = 0;
    for (auto _ : state) {
        const RenderImage img = dev->render(scene().camera, s, &t);
        benchmark::DoNotOptimize(img.rgba.data());
        frame_s += t.total_seconds;
        kernel_s += t.kernel_seconds;
    }
    state.counters["frame_s"] = frame_s / double(state.iterations());
    state.counters["kernel_s"] = kernel_s / double(state.iterations());
}

// MinMaxOctree::tightened of the scene's D2VR octree (first-order leaf bounds).
void BM_OctreeTightenD2vr(benchmark::State& state) {
    const double cpu0 = process_cpu_s();
    for (auto _ : state) {
        const MinMaxOctree t = scene().d2vr_tree->tightened(*scene().d2vr);
        benchmark::DoNotOptimize(t.node_count());
    }
    state.counters["cpu_s"] = (process_cpu_s() - cpu0) / double(state.iterations());
}

// Frames against the octree's depth (arg depth; the tree is built before the timing), per mode
// (arg mode: kArgModes): depth 8 is what RenderContext deepens to (one level past the automatic
// 7) once renders reuse the field.
void BM_D2vrDepth(benchmark::State& state) {
    const int depth = int(state.range(0));
    static std::unique_ptr<MinMaxOctree> trees[MinMaxOctree::kMaxDepth + 1];
    if (!trees[depth]) trees[depth] = std::make_unique<MinMaxOctree>(MinMaxOctree::build(*scene().d2vr, depth));
    const RenderSettings s = settings_for(kArgModes[state.range(1)], true);
    RenderStats st;
    double render_s = 0;
    const double cpu0 = process_cpu_s();
    for (auto _ : state) {
        const RenderImage img = render(*scene().d2vr, scene().camera, s, &st, {}, nullptr, trees[depth].get());
        benchmark::DoNotOptimize(img.rgba.data());
        render_s += st.stage("render")->seconds;
    }
    state.counters["frame_s"] = render_s / double(state.iterations());
    state.counters["cpu_s"] = (process_cpu_s() - cpu0) / double(state.iterations());
    state.counters["samples"] = double(st.samples);
    state.counters["build_s"] = trees[depth]->build_seconds();
}

void BM_OctreeBuildD2vr(benchmark::State& state) {
    const double cpu0 = process_cpu_s();
    for (auto _ : state) {
        MinMaxOctree t = MinMaxOctree::build(*scene().d2vr, int(state.range(0)));
        benchmark::DoNotOptimize(&t);
    }
    state.counters["cpu_s"] = (process_cpu_s() - cpu0) / double(state.iterations());
}
void BM_OctreeBuildGrid(benchmark::State& state) {
    const double cpu0 = process_cpu_s();
    for (auto _ : state) {
        MinMaxOctree t = MinMaxOctree::build(*scene().grid, int(state.range(0)));
        benchmark::DoNotOptimize(&t);
    }
    state.counters["cpu_s"] = (process_cpu_s() - cpu0) / double(state.iterations());
}
// Building the field from the scene's set (filtering into the sampling tables), as every first
// image pays it (finite-difference gradients: nothing else is made).
void BM_ProjectionFieldBuild(benchmark::State& state) {
    ProjectionFieldOptions po;
    po.interpolation = Interpolation::linear;
    const double cpu0 = process_cpu_s();
    for (auto _ : state) {
        ProjectionField f(*scene().set, po);
        benchmark::DoNotOptimize(&f);
    }
    state.counters["cpu_s"] = (process_cpu_s() - cpu0) / double(state.iterations());
}

// The first isosurface image from the scan (issue 15's target: <= 0.25 s on two cores): the
// field, its octree (the RenderContext's choice of depth) and one frame, every one-time cost in.
// Arg: pixel stride of the first image (1: the full image; 4: the coarse image the Blender engine
// shows first, every 4th pixel cast, nothing refined, its octree sized for those rays).
void BM_FirstIsoImage(benchmark::State& state) {
    ProjectionFieldOptions po;
    po.interpolation = Interpolation::linear;
    RenderSettings s = settings_for(RenderMode::isosurface, true);
    s.pixel_stride = std::size_t(state.range(0));
    s.refine_threshold = -1.0;
    double field_s = 0, octree_s = 0, frame_s = 0;
    const double cpu0 = process_cpu_s();
    for (auto _ : state) {
        const auto t0 = std::chrono::steady_clock::now();
        ProjectionField f(*scene().set, po);
        field_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        RenderContext ctx(f);
        RenderStats st;
        const RenderImage img = render(ctx, scene().camera, s, &st);
        benchmark::DoNotOptimize(img.rgba.data());
        octree_s += st.stage("octree build")->seconds;
        frame_s += st.stage("render")->seconds;
    }
    const double n = double(state.iterations());
    state.counters["field_s"] = field_s / n;
    state.counters["octree_s"] = octree_s / n;
    state.counters["frame_s"] = frame_s / n;
    state.counters["cpu_s"] = (process_cpu_s() - cpu0) / n;
}

// The octree walk alone: every camera ray of the scene walked through the D2VR octree with the
// isosurface's cull predicate (no samples), what push_children and next cost per frame.
void BM_OctreeWalkIso(benchmark::State& state) {
    const MinMaxOctree& tree = *scene().d2vr_tree;
    const Camera& cam = scene().camera;
    const float iso = 0.5f;
    std::uint64_t visited = 0;
    for (auto _ : state) {
        visited = 0;
        for (std::size_t j = 0; j < cam.resolution_y; ++j)
            for (std::size_t i = 0; i < cam.resolution_x; ++i) {
                const Ray r = cam.ray(i, j);
                OctreeRayWalker w;
                if (!w.start(tree, r.o, r.d, r.t_min, r.t_max)) continue;
                OctreeRayWalker::Node node;
                while (w.next([iso](float lo, float hi) { return !(lo <= iso && iso <= hi); }, node, visited))
                    benchmark::DoNotOptimize(node.t1);
            }
    }
    state.counters["nodes"] = double(visited);
    state.counters["nodes_per_s"] = benchmark::Counter(double(visited) * double(state.iterations()),
                                                       benchmark::Counter::kIsRate);
}

void BM_SceneSetup(benchmark::State& state) {
    for (auto _ : state) benchmark::DoNotOptimize(&scene());
    state.counters["scan_s"] = scene().scan_s;
    state.counters["grid_fbp_s"] = scene().grid_s;
    state.counters["octree_depth"] = scene().d2vr_tree->depth();
}

}  // namespace

BENCHMARK(BM_SceneSetup)->Iterations(1)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_D2vrIso)->ArgName("octree")->Arg(0)->Arg(1)->Arg(2)->Arg(3)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(2);
BENCHMARK(BM_D2vrDvr)->ArgName("octree")->Arg(0)->Arg(1)->Arg(2)->Arg(3)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(2);
BENCHMARK(BM_D2vrDvrRamp)->ArgName("octree")->Arg(1)->Arg(3)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(2);
BENCHMARK(BM_D2vrMip)->ArgName("octree")->Arg(0)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(2);
BENCHMARK(BM_D2vrDrr)->ArgName("octree")->Arg(0)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(2);
BENCHMARK(BM_GridIso)->ArgName("octree")->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(2);
BENCHMARK(BM_GridDvr)->ArgName("octree")->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(2);
BENCHMARK(BM_D2vrStride)->ArgNames({"mode", "stride", "inv_threshold"})->ArgsProduct({{0, 1, 2}, {2}, {64, 16}})
    ->Args({0, 4, 0})->Args({1, 4, 0})->Args({2, 4, 0})->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(2);
BENCHMARK(BM_D2vrDepth)->ArgNames({"depth", "mode"})->ArgsProduct({{5, 6, 7, 8}, {0, 1, 2}})->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(2);
BENCHMARK(BM_DeviceKernel)->ArgNames({"target", "mode"})->ArgsProduct({{0, 1}, {0, 1, 2}})->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(1);
BENCHMARK(BM_OctreeTightenD2vr)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(2);
BENCHMARK(BM_OctreeBuildD2vr)->ArgName("depth")->Arg(0)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(2);
BENCHMARK(BM_ProjectionFieldBuild)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(2);
BENCHMARK(BM_FirstIsoImage)->ArgName("stride")->Arg(1)->Arg(4)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(1);
BENCHMARK(BM_OctreeWalkIso)->Unit(benchmark::kMillisecond)->Iterations(2);
BENCHMARK(BM_OctreeBuildGrid)->ArgName("depth")->Arg(0)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(2);

// The scene (scan, fields, octrees) is made before any benchmark runs, so that with
// --benchmark_enable_random_interleaving no timed repetition pays for it.
int main(int argc, char** argv) {
    benchmark::Initialize(&argc, argv);
    if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
    scene();
    benchmark::RunSpecifiedBenchmarks();
    benchmark::Shutdown();
    return 0;
}
