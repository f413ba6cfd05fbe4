// SPDX-License-Identifier: GPL-3.0-or-later
// Z-slabs and sort-last rendering (slabs.hpp, view_domain.hpp, renderer.hpp's render_partial):
// what d2vr.distributed sends to workers and composites. ViewDomain and PartialImage pickle (their
// state is plain arrays), so Dask can ship them.
#include "bindings.hpp"

#include <d2vr/field.hpp>
#include <d2vr/renderer.hpp>
#include <d2vr/slabs.hpp>
#include <d2vr/view_domain.hpp>

#include <tbb/global_control.h>

#include <limits>
#include <memory>
#include <mutex>

namespace d2vr::python {

namespace {

py::array_t<float> copy_floats(const std::vector<float>& v, std::vector<py::ssize_t> shape) {
    py::array_t<float> a(shape);
    std::copy(v.begin(), v.end(), a.mutable_data());
    return a;
}

std::vector<float> floats_of(const char* where, const char* param, const py::object& obj, std::size_t n) {
    const FloatArray a = real_floats(where, param, obj);
    if (std::size_t(a.size()) != n)
        throw_error<ShapeError>(where, ": ", param, " has ", a.size(), " values; expected ", n);
    return std::vector<float>(a.data(), a.data() + a.size());
}

PartialImage make_partial(const std::string& mode, std::size_t width, std::size_t height, const py::object& rgba,
                          const py::object& depth) {
    PartialImage p;
    p.mode = parse_enum<RenderMode>(mode);
    p.width = width;
    p.height = height;
    p.rgba = floats_of("PartialImage", "rgba", rgba, 4 * width * height);
    p.depth = floats_of("PartialImage", "depth", depth, width * height);
    return p;
}

ViewDomain make_domain(const py::object& matrices, std::size_t rows, std::size_t cols, std::array<double, 3> lo,
                       std::array<double, 3> hi, bool projective) {
    const FloatArray m = real_floats("ViewDomain", "matrices", matrices);
    if (m.size() % 12 != 0 || m.size() == 0)
        throw_error<ShapeError>("ViewDomain: matrices has ", m.size(), " values; expected K x 3 x 4 (K >= 1)");
    std::vector<ViewMatrix> mats(std::size_t(m.size()) / 12);
    for (std::size_t i = 0; i < mats.size(); ++i) std::copy_n(m.data() + 12 * i, 12, mats[i].begin());
    Aabb box;
    box.lo = lo;
    box.hi = hi;
    return ViewDomain(mats, rows, cols, box, projective);
}


}  // namespace

void bind_slabs(py::module_& m) {
    // One process-wide cap on TBB's threads: a Dask worker process sharing a machine with others
    // (d2vr.distributed sets it to the worker's share of the cores).
    m.def(
        "set_max_threads",
        [](std::size_t n) {
            static std::mutex mtx;
            static std::unique_ptr<tbb::global_control> cap;
            std::lock_guard<std::mutex> lock(mtx);
            cap.reset();
            if (n > 0) cap = std::make_unique<tbb::global_control>(tbb::global_control::max_allowed_parallelism, n);
        },
        py::arg("n"), "Cap the threads d2vr's parallel loops use in this process (0: TBB's default, every core).");
    m.def(
        "max_threads",
        [] { return tbb::global_control::active_value(tbb::global_control::max_allowed_parallelism); },
        "The threads d2vr's parallel loops may use now.");
    m.attr("SLAB_APRON_ROWS") = kSlabApronRows;
    m.attr("SLAB_APRON_ROWS_BSPLINE") = kSlabApronRowsBspline;
    m.def(
        "slab_rows",
        [](const ProjectionSet& set, double z0, double z1, double margin_mm, std::size_t apron_rows) {
            const SlabRows r = slab_rows(set, z0, z1, margin_mm, apron_rows);
            return py::make_tuple(r.first, r.end);
        },
        py::arg("set"), py::arg("z0"), py::arg("z1"), py::arg("margin_mm") = 0.0, py::arg("apron_rows") = kSlabApronRows,
        "Detector rows (first, end) a ProjectionField needs for z0 <= z < z1, widened by margin_mm in z and by "
        "apron_rows rows (SLAB_APRON_ROWS_BSPLINE for B-spline fields).");
    m.def(
        "slab_rows",
        [](const ParallelGeometry& g, std::size_t rows, double z0, double z1, double margin_mm, std::size_t apron_rows) {
            const SlabRows r = slab_rows(g, rows, z0, z1, margin_mm, apron_rows);
            return py::make_tuple(r.first, r.end);
        },
        py::arg("geometry"), py::arg("rows"), py::arg("z0"), py::arg("z1"), py::arg("margin_mm") = 0.0,
        py::arg("apron_rows") = kSlabApronRows,
        "The same for a parallel geometry (center_v_px set) on a detector of `rows` rows, without the data.");
    m.def(
        "slab_subset",
        [](const ProjectionSet& set, std::size_t first, std::size_t end) {
            py::gil_scoped_release nogil;
            return slab_subset(set, SlabRows{first, end});
        },
        py::arg("set"), py::arg("first"), py::arg("end"),
        "The rows [first, end) as a ProjectionSet whose rows see what they saw in `set` (parallel: center_v_px "
        "moved; cone: a ConeVectorGeometry with the detectors moved along v).");
    m.def("slab_edges", py::overload_cast<const ProjectionSet&, std::size_t>(&slab_edges), py::arg("set"), py::arg("n"),
          "n + 1 edges of n equal z-slabs over the set's covered z range.");
    m.def("slab_edges", py::overload_cast<std::array<double, 2>, std::size_t>(&slab_edges), py::arg("z"), py::arg("n"),
          "n + 1 edges of n equal z-slabs over [z_min, z_max].");
    m.def("parallel_covered_z_mm", &parallel_covered_z_mm, py::arg("geometry"), py::arg("rows"),
          "The z range (mm) `rows` detector rows of a parallel geometry cover (center_v_px set).");

    py::class_<RayDomain>(m, "RayDomain", "Where rays are inside a domain (ViewDomain).");
    py::class_<ViewDomain, RayDomain>(m, "ViewDomain",
                           "A projection set's domain as geometry alone (matrices, detector, covered box): the lattice "
                           "render_partial clips rays to. Pickles.")
        .def(py::init(&make_domain), py::arg("matrices"), py::arg("rows"), py::arg("cols"), py::arg("box_lo"),
             py::arg("box_hi"), py::arg("projective"))
        .def_static("of", &ViewDomain::of, py::arg("set"), "The domain of a set.")
        .def_property_readonly("matrices", [](const ViewDomain& d) { return matrices_array(d.matrices()); })
        .def_property_readonly("rows", &ViewDomain::rows)
        .def_property_readonly("cols", &ViewDomain::cols)
        .def_property_readonly("box_lo", [](const ViewDomain& d) { return d.box().lo; })
        .def_property_readonly("box_hi", [](const ViewDomain& d) { return d.box().hi; })
        .def_property_readonly("projective", &ViewDomain::projective)
        .def(
            "clip_ray",
            [](const ViewDomain& d, std::array<double, 3> o, std::array<double, 3> dir, double t0, double t1) -> py::object {
                if (!d.clip_ray(o, dir, t0, t1)) return py::none();
                return py::make_tuple(t0, t1);
            },
            py::arg("o"), py::arg("d"), py::arg("t0") = 0.0, py::arg("t1") = std::numeric_limits<double>::infinity(),
            "(t0, t1) of the ray o + t d inside the domain, or None.")
        .def(py::pickle(
            [](const ViewDomain& d) {
                return py::make_tuple(matrices_array(d.matrices()), d.rows(), d.cols(), d.box().lo, d.box().hi, d.projective());
            },
            [](const py::tuple& t) {
                return make_domain(t[0], t[1].cast<std::size_t>(), t[2].cast<std::size_t>(),
                                   t[3].cast<std::array<double, 3>>(), t[4].cast<std::array<double, 3>>(), t[5].cast<bool>());
            }));

    py::class_<PartialImage>(m, "PartialImage",
                             "One z-segment's share of every ray (render_partial): rgba (H, W, 4) and depth (H, W) as "
                             "renderer.hpp describes them per mode. Pickles.")
        .def(py::init(&make_partial), py::arg("mode"), py::arg("width"), py::arg("height"), py::arg("rgba"),
             py::arg("depth"))
        .def_property_readonly("mode", [](const PartialImage& p) { return to_string(p.mode); })
        .def_readonly("width", &PartialImage::width)
        .def_readonly("height", &PartialImage::height)
        .def_property_readonly(
            "rgba", [](const PartialImage& p) { return copy_floats(p.rgba, {py::ssize_t(p.height), py::ssize_t(p.width), 4}); })
        .def_property_readonly(
            "depth", [](const PartialImage& p) { return copy_floats(p.depth, {py::ssize_t(p.height), py::ssize_t(p.width)}); })
        .def(py::pickle(
            [](const PartialImage& p) {
                return py::make_tuple(to_string(p.mode), p.width, p.height,
                                      copy_floats(p.rgba, {py::ssize_t(p.rgba.size())}),
                                      copy_floats(p.depth, {py::ssize_t(p.depth.size())}));
            },
            [](const py::tuple& t) {
                return make_partial(t[0].cast<std::string>(), t[1].cast<std::size_t>(), t[2].cast<std::size_t>(), t[3], t[4]);
            }));

    m.def(
        "render_partial",
        [](const py::object& field_obj, const Camera& camera, const RenderSettings& settings, const RayDomain& lattice,
           double z0, double z1, bool closed_top) {
            if (!py::isinstance<Field>(field_obj))
                throw_error<InvalidArgument>("render_partial: field must be a d2vr.Field; got ",
                                             std::string(py::str(py::type::of(field_obj))));
            const std::shared_ptr<RenderContext> context = context_of(field_obj);
            const Camera cam = camera;
            const RenderSettings s = settings;
            PartialImage p;
            RenderStats stats;
            run_interruptible([&](const std::atomic<bool>& interrupted) {
                p = render_partial(*context, cam, s, lattice, RaySegment{z0, z1, closed_top}, &stats,
                                   interruptible({}, interrupted));
            });
            return p;
        },
        py::arg("field"), py::arg("camera"), py::arg("settings"), py::arg("lattice"),
        py::arg("z0") = -std::numeric_limits<double>::infinity(), py::arg("z1") = std::numeric_limits<double>::infinity(),
        py::arg("closed_top") = true,
        "The samples with z0 <= z < z1 (z1 included if closed_top) on the lattice of `lattice` (the whole set's "
        "ViewDomain) -> PartialImage. Composite neighbours with composite(), then finish_partial().");
    m.def(
        "composite",
        [](const PartialImage& a, const PartialImage& b) {
            py::gil_scoped_release nogil;
            return composite(a, b);
        },
        py::arg("a"), py::arg("b"),
        "Merge the partial images of two adjacent z-segments (either order): dvr over, mip max, drr sum, iso nearest.");
    m.def(
        "finish_partial",
        [](const PartialImage& p, const RenderSettings& settings) {
            RenderImage img;
            {
                py::gil_scoped_release nogil;
                img = finish_partial(p, settings);
            }
            const py::ssize_t h = py::ssize_t(img.height), w = py::ssize_t(img.width);
            py::array_t<float> rgba = own(std::move(img.rgba), {h, w, 4});
            py::object depth = py::none();
            if (!img.depth.empty()) depth = own(std::move(img.depth), {h, w});
            return py::make_tuple(rgba, depth);
        },
        py::arg("partial"), py::arg("settings"),
        "The image of a composited PartialImage -> (rgba (H, W, 4), depth (H, W) for iso or None), background and "
        "value window applied as render() applies them.");
}

}  // namespace d2vr::python
