// SPDX-License-Identifier: GPL-3.0-or-later
// Binding of field.hpp, projection_field.hpp, grid_field.hpp and metrics.hpp. Sampling releases
// the GIL, so Python threads can sample concurrently.
#include "bindings.hpp"

#include <d2vr/grid_field.hpp>
#include <d2vr/metrics.hpp>
#include <d2vr/projection_field.hpp>

namespace d2vr::python {

namespace {
py::array_t<float> sample_values(const Field& f, const py::object& points) {
    const FloatArray p = real_floats("Field.values", "points", points);
    const std::size_t n = check_points("Field.values", p);
    py::array_t<float> out(n);
    float* o = out.mutable_data();
    const float* in = p.data();
    py::gil_scoped_release nogil;
    f.values(in, n, o);
    return out;
}
py::array_t<float> sample_gradients(const Field& f, const py::object& points) {
    const FloatArray p = real_floats("Field.gradients", "points", points);
    const std::size_t n = check_points("Field.gradients", p);
    py::array_t<float> out({n, std::size_t(3)});
    float* o = out.mutable_data();
    const float* in = p.data();
    py::gil_scoped_release nogil;
    f.gradients(in, n, o);
    return out;
}
std::array<double, 3> as3(const char* where, const std::vector<double>& v) {
    if (v.size() != 3) throw_error<ShapeError>(where, ": expected 3 coordinates (x, y, z), got ", v.size());
    return {v[0], v[1], v[2]};
}
std::array<std::size_t, 3> grid_size(const py::object& size) {
    if (py::isinstance<py::int_>(size)) {
        const auto n = size.cast<long>();
        if (n <= 0) throw_error<ShapeError>("GridField.reconstruct: size is ", n, "; expected >= 1");
        return {std::size_t(n), std::size_t(n), std::size_t(n)};
    }
    auto v = size.cast<std::vector<long>>();
    if (v.size() != 3) throw_error<ShapeError>("GridField.reconstruct: size has ", v.size(), " entries; expected (nx, ny, nz)");
    for (long x : v)
        if (x <= 0) throw_error<ShapeError>("GridField.reconstruct: size entry ", x, "; expected >= 1");
    return {std::size_t(v[0]), std::size_t(v[1]), std::size_t(v[2])};
}
py::dict stats_dict(const ErrorStats& s) {
    py::dict d;
    d["rms"] = s.rms;
    d["max_abs"] = s.max_abs;
    d["grad_mean_deg"] = s.grad_mean_deg;
    d["grad_p95_deg"] = s.grad_p95_deg;
    d["count"] = s.count;
    d["skipped"] = s.skipped;
    return d;
}
}  // namespace

void bind_fields(py::module_& m) {
    py::class_<Field, std::shared_ptr<Field>>(m, "Field", "A scalar field sampled in batches (world mm).",
                                              py::dynamic_attr())  // holds its render_context
        .def("values", &sample_values, py::arg("points"), "f at (N, 3) points -> (N,); NaN outside the domain.")
        .def("gradients", &sample_gradients, py::arg("points"), "grad f at (N, 3) points -> (N, 3).")
        .def_property_readonly("bounds",
                               [](const Field& f) {
                                   const Aabb b = f.bounds();
                                   return py::make_tuple(b.lo, b.hi);
                               })
        .def(
            "clip_ray",
            [](const Field& f, std::vector<double> o, std::vector<double> d, double t0, double t1) -> py::object {
                if (!f.clip_ray(as3("Field.clip_ray", o), as3("Field.clip_ray", d), t0, t1)) return py::none();
                return py::make_tuple(t0, t1);
            },
            py::arg("origin"), py::arg("direction"), py::arg("t0") = 0.0, py::arg("t1") = 1e30)
        .def_property_readonly("lookups_per_value", &Field::lookups_per_value)
        .def_property_readonly("view_stages", &Field::view_stages,
                               "View counts after which isosurface and point-DVR samples test their value class on "
                               "partial sums (view_stages.hpp); [] for none.")
        .def_property_readonly("name", &Field::name)
        .def("__repr__", [](const Field& f) { return "<d2vr.Field " + f.name() + ">"; });

    m.def("view_stages_supported", &view_stages_supported,
          "Whether this build has the sign-test sampler (AVX2 and FMA): else every field's "
          "view_stages is [].");

    py::class_<ProjectionField, Field, std::shared_ptr<ProjectionField>>(
        m, "ProjectionField", "D2VR: f(x) = sum_i w_i Q_i(M_i x) straight from the filtered projections.")
        .def(py::init([](std::shared_ptr<ProjectionSet> set, const std::string& interpolation, const py::object& filter,
                         std::optional<double> cutoff, const std::string& gradient, bool with_gradients,
                         const std::string& storage) {
                 ProjectionFieldOptions o;
                 o.interpolation = parse_enum<Interpolation>(interpolation);
                 // filter: ProjectionFieldOptions::filter (a FilterOptions), or its window's name
                 // with cutoff= beside it (the short form).
                 if (py::isinstance<FilterOptions>(filter)) {
                     if (cutoff)
                         throw_error<InvalidArgument>("ProjectionField: cutoff given with a FilterOptions; expected "
                                                      "the cut-off inside it (FilterOptions(cutoff=...))");
                     o.filter = filter.cast<FilterOptions>();
                 } else {
                     o.filter.window = parse_enum<FilterWindow>(filter.cast<std::string>());
                     o.filter.cutoff = cutoff.value_or(1.0);
                 }
                 o.gradient = parse_enum<GradientMethod>(gradient);
                 o.with_gradients = with_gradients;
                 o.storage = parse_enum<TableStorage>(storage);
                 py::gil_scoped_release nogil;
                 // Shares the set (kept only for spectral gradients made on demand), never copies it.
                 return std::make_shared<ProjectionField>(std::shared_ptr<const ProjectionSet>(std::move(set)), o);
             }),
             py::arg("set"), py::arg("interpolation") = "linear", py::arg("filter") = "ram-lak", py::arg("cutoff") = py::none(),
             py::arg("gradient") = "finite-difference", py::arg("with_gradients") = false, py::arg("storage") = "float32",
             "ProjectionField(set, interpolation, filter, gradient, with_gradients, storage): ProjectionFieldOptions'\n"
             "members; filter is a FilterOptions or a window name (then cutoff= is FilterOptions.cutoff); storage\n"
             "'float32' or 'float16' (TableStorage: half the tables' memory, docs/memory_model.md).")
        .def_static(
            "estimate_bytes",
            [](const py::object& set_or_shape, const std::string& interpolation, const std::string& gradient,
               bool with_gradients, const std::string& storage, std::size_t apron, bool cone, bool set_shared) {
                // The memory model (ProjectionFieldBytes) of the field these arguments would build.
                ProjectionFieldOptions o;
                o.interpolation = parse_enum<Interpolation>(interpolation);
                o.gradient = parse_enum<GradientMethod>(gradient);
                o.with_gradients = with_gradients;
                o.storage = parse_enum<TableStorage>(storage);
                o.filter.apron = apron;
                ProjectionFieldBytes b;
                if (py::isinstance<ProjectionSet>(set_or_shape)) {
                    b = ProjectionField::estimate_bytes(set_or_shape.cast<const ProjectionSet&>(), o, set_shared);
                } else {
                    const auto shape = set_or_shape.cast<std::vector<long>>();
                    if (shape.size() != 3 || shape[0] <= 0 || shape[1] <= 0 || shape[2] <= 0)
                        throw_error<ShapeError>("ProjectionField.estimate_bytes: shape has ", shape.size(),
                                                " entries; expected (views, rows, cols), each >= 1");
                    b = ProjectionField::estimate_bytes(std::size_t(shape[0]), std::size_t(shape[1]),
                                                        std::size_t(shape[2]), o, cone, set_shared);
                }
                py::dict d;
                d["tables"] = b.tables;
                d["derivative_tables"] = b.derivative_tables;
                d["retained_set"] = b.retained_set;
                d["clip"] = b.clip;
                d["filter_block"] = b.filter_block;
                d["per_view_held"] = b.per_view_held;
                d["held"] = b.held();
                d["build_peak"] = b.build_peak(with_gradients && o.gradient == GradientMethod::spectral);
                return d;
            },
            py::arg("set_or_shape"), py::arg("interpolation") = "linear", py::arg("gradient") = "finite-difference",
            py::arg("with_gradients") = false, py::arg("storage") = "float32", py::arg("apron") = FilterOptions{}.apron,
            py::arg("cone") = false, py::arg("set_shared") = true,
            "The memory model of a ProjectionField (C++ ProjectionField::estimate_bytes, the formula the\n"
            "constructor's allocation check uses): a ProjectionSet or a (views, rows, cols) shape -> dict of\n"
            "bytes: tables, derivative_tables, retained_set, clip, filter_block, per_view_held, held, build_peak.\n"
            "set_shared: the Python constructor shares the set (no private copy), hence True.")
        .def(
            "coverage",
            [](const ProjectionField& f, const py::object& points) {
                const FloatArray p = real_floats("ProjectionField.coverage", "points", points);
                const std::size_t n = check_points("ProjectionField.coverage", p);
                py::array_t<float> out(n);
                f.coverage(p.data(), n, out.mutable_data());
                return out;
            },
            py::arg("points"), "Fraction of views whose detector sees each point.")
        .def_property_readonly("projective", &ProjectionField::projective,
                               "Cone beam: u = uw / w per view and the FDK distance weight 1 / w^2 per sample.")
        .def_property_readonly("views", &ProjectionField::views)
        .def_property_readonly("rows", &ProjectionField::rows)
        .def_property_readonly("cols", &ProjectionField::cols)
        .def_property_readonly("interpolation", [](const ProjectionField& f) { return to_string(f.options().interpolation); })
        .def_property_readonly("filter", [](const ProjectionField& f) { return f.options().filter; },
                               "the FilterOptions it was filtered with (a copy)")
        .def_property_readonly("gradient", [](const ProjectionField& f) { return to_string(f.options().gradient); },
                               "'finite-difference' or 'spectral' (ProjectionFieldOptions::gradient)")
        .def_property_readonly("gradient_method", [](const ProjectionField& f) {
            warn_deprecated("ProjectionField.gradient_method", "ProjectionField.gradient");
            return to_string(f.options().gradient);
        }, "deprecated: ProjectionField.gradient")
        .def_property_readonly("finite_difference_steps_mm", &ProjectionField::finite_difference_steps_mm,
                               "Steps (x, y, z) in mm of the finite-difference gradient.")
        .def_property_readonly("has_gradients", &ProjectionField::has_gradients)
        .def_property_readonly("storage", [](const ProjectionField& f) { return to_string(f.options().storage); },
                               "'float32' or 'float16' (ProjectionFieldOptions::storage)")
        .def_property_readonly("memory_bytes", &ProjectionField::memory_bytes,
                               "Bytes the field holds now (tables, derivative tables, a private set copy, clip "
                               "coefficients); estimate_bytes(...)['held'] predicts it")
        .def("ensure_gradients", [](const ProjectionField& f) {
            py::gil_scoped_release nogil;
            f.ensure_gradients();
        })
        .def(
            "packed_tables",
            [](const ProjectionField& f, bool derivative) {
                // (K, rows_padded, pitch) float32 copy of the sampling tables, for a GPU upload.
                if (derivative) f.ensure_gradients();
                const ViewTable t0 = f.view_table(0, false);
                py::array_t<float> a({f.views(), t0.rows_padded, t0.pitch});
                float* dst = a.mutable_data();
                for (std::size_t i = 0; i < f.views(); ++i) {
                    const ViewTable t = f.view_table(i, derivative);
                    const float* src = derivative ? t.dq_du : t.q;
                    dst = std::copy(src, src + t.rows_padded * t.pitch, dst);
                }
                py::dict d;
                d["data"] = a;
                d["apron_u"] = t0.apron_u;
                d["apron_v"] = t0.apron_v;
                return d;
            },
            py::arg("derivative") = false)
        .def_property_readonly("weights", [](const ProjectionField& f) { return py::array_t<float>(f.weights().size(), f.weights().data()); })
        .def_property_readonly("matrices", [](const ProjectionField& f) {
            py::array_t<float> a({f.views(), std::size_t(3), std::size_t(4)});
            float* p = a.mutable_data();
            for (const auto& mat : f.matrices()) p = std::copy(mat.begin(), mat.end(), p);
            return a;
        });

    py::class_<GridField, Field, std::shared_ptr<GridField>>(m, "GridField",
                                                             "Grid baseline: voxels ([z][y][x]) over a box, interpolated.")
        .def(py::init([](const py::object& data_obj, std::vector<double> lo, std::vector<double> hi,
                         const std::string& interpolation) {
                 const FloatArray data = real_floats("GridField", "data", data_obj);
                 if (data.ndim() != 3)
                     throw_error<ShapeError>("GridField: data must have 3 dimensions (nz, ny, nx); got ndim ", data.ndim());
                 Aabb box{as3("GridField lo", lo), as3("GridField hi", hi)};
                 std::vector<float> copy(data.data(), data.data() + data.size());
                 const std::array<std::size_t, 3> n{std::size_t(data.shape(2)), std::size_t(data.shape(1)), std::size_t(data.shape(0))};
                 return std::make_shared<GridField>(std::move(copy), n, box, parse_enum<Interpolation>(interpolation));
             }),
             py::arg("data"), py::arg("lo"), py::arg("hi"), py::arg("interpolation") = "linear")
        .def_static(
            "reconstruct",
            [](const Field& field, py::object size, py::object lo, py::object hi, const std::string& interpolation,
               py::object progress) {
                Aabb box = field.bounds();
                if (!lo.is_none()) box.lo = as3("GridField.reconstruct lo", lo.cast<std::vector<double>>());
                if (!hi.is_none()) box.hi = as3("GridField.reconstruct hi", hi.cast<std::vector<double>>());
                const auto n = grid_size(size);
                const auto interp = parse_enum<Interpolation>(interpolation);
                auto cb = make_progress(progress);
                std::shared_ptr<GridField> grid;
                run_interruptible([&](const std::atomic<bool>& interrupted) {
                    grid = std::make_shared<GridField>(
                        GridField::reconstruct(field, n, box, interp, interruptible(cb, interrupted)));
                });
                return grid;
            },
            py::arg("field"), py::arg("size"), py::arg("lo") = py::none(), py::arg("hi") = py::none(),
            py::arg("interpolation") = "linear", py::arg("progress") = py::none(),
            "FBP onto a grid: every voxel centre sampled from `field` (default box: the field's bounds).")
        .def("with_interpolation",
             [](const GridField& g, const std::string& i) { return std::make_shared<GridField>(g.with_interpolation(parse_enum<Interpolation>(i))); })
        .def_property_readonly("data",
                               [](const GridField& g) {
                                   const auto n = g.size_xyz();
                                   py::array_t<float> a({n[2], n[1], n[0]});
                                   std::copy(g.data().begin(), g.data().end(), a.mutable_data());
                                   return a;
                               })
        .def_property_readonly("size_xyz", &GridField::size_xyz)
        .def_property_readonly("voxel_mm", &GridField::voxel_mm)
        .def_property_readonly("interpolation", [](const GridField& g) { return to_string(g.interpolation()); })
        .def_property_readonly("reconstruction_seconds", &GridField::reconstruction_seconds);

    m.def(
        "random_points",
        [](const std::string& shape, double radius_mm, double z_lo_mm, double z_hi_mm, std::size_t n, std::uint64_t seed,
           py::object lo, py::object hi) {
            SampleRegion r;
            r.shape = parse_enum<SampleRegion::Shape>(shape);
            if (r.shape == SampleRegion::Shape::box)
                r.box = Aabb{as3("random_points lo", lo.cast<std::vector<double>>()), as3("random_points hi", hi.cast<std::vector<double>>())};
            r.radius_mm = radius_mm;
            r.z_lo_mm = z_lo_mm;
            r.z_hi_mm = z_hi_mm;
            const auto p = random_points(r, n, seed);
            py::array_t<float> a({n, std::size_t(3)});
            std::copy(p.begin(), p.end(), a.mutable_data());
            return a;
        },
        py::arg("shape") = "cylinder", py::arg("radius_mm") = 1.0, py::arg("z_lo_mm") = -1.0, py::arg("z_hi_mm") = 1.0,
        py::arg("n") = 10000, py::arg("seed") = 1, py::arg("lo") = py::none(), py::arg("hi") = py::none(),
        "Seeded uniform random points in a cylinder about z or a box -> (n, 3) float32.");
}

void bind_field_error(py::module_& m) {
    m.def(
        "field_error",
        [](const Field& field, const AnalyticField& reference, const py::object& points_obj, bool with_gradients,
           double grad_floor) {
            const FloatArray points = real_floats("field_error", "points", points_obj);
            const std::size_t n = check_points("field_error", points);
            std::vector<float> p(points.data(), points.data() + 3 * n);
            py::gil_scoped_release nogil;
            const ErrorStats s = field_error(field, reference, p, with_gradients, grad_floor);
            py::gil_scoped_acquire gil;
            return stats_dict(s);
        },
        py::arg("field"), py::arg("reference"), py::arg("points"), py::arg("with_gradients") = false,
        py::arg("grad_floor") = 1e-6, "RMS / max value error and gradient angle errors (deg) against an analytic field.");
}

}  // namespace d2vr::python
