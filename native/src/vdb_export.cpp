// SPDX-License-Identifier: GPL-3.0-or-later
// OpenVDB export. Built in the core library (default visibility): OpenVDB's registries must not
// be hidden inside the pybind11 module (BLENDER.md: openvdb::initialize() segfaults there).
#include <d2vr/atomic_file.hpp>
#include <d2vr/error.hpp>
#include <d2vr/vdb_export.hpp>

#include <openvdb/openvdb.h>
#include <openvdb/tools/Dense.h>
#include <openvdb/tools/Prune.h>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <mutex>
#include <type_traits>

namespace d2vr {

namespace fs = std::filesystem;

namespace {

constexpr const char* kWhere = "export_vdb";

void init_openvdb() {
    static std::once_flag once;
    std::call_once(once, [] { openvdb::initialize(); });
}

/// Central differences in mm (one-sided at the faces), xyz per voxel, [z][y][x].
std::vector<float> central_gradient(const float* f, std::array<std::size_t, 3> n, std::array<double, 3> h) {
    const std::size_t nx = n[0], ny = n[1], nz = n[2];
    std::vector<float> g(3 * nx * ny * nz);
    auto at = [&](std::size_t i, std::size_t j, std::size_t k) { return static_cast<double>(f[(k * ny + j) * nx + i]); };
    auto diff = [&](std::size_t i, std::size_t j, std::size_t k, int axis) {
        const std::size_t c = axis == 0 ? i : axis == 1 ? j : k, m = n[static_cast<std::size_t>(axis)];
        if (m < 2) return 0.0;
        const std::size_t lo = c > 0 ? c - 1 : c, hi = c + 1 < m ? c + 1 : c;
        auto val = [&](std::size_t q) {
            return axis == 0 ? at(q, j, k) : axis == 1 ? at(i, q, k) : at(i, j, q);
        };
        return (val(hi) - val(lo)) / (static_cast<double>(hi - lo) * h[static_cast<std::size_t>(axis)]);
    };
    tbb::parallel_for(std::size_t(0), nz, [&](std::size_t k) {
        for (std::size_t j = 0; j < ny; ++j)
            for (std::size_t i = 0; i < nx; ++i) {
                float* o = g.data() + 3 * ((k * ny + j) * nx + i);
                for (int a = 0; a < 3; ++a) o[a] = static_cast<float>(diff(i, j, k, a));
            }
    });
    return g;
}

/// Whether `back` holds exactly the active values of `written` (tiles included) and no others.
template <class GridT>
bool same_active_values(const GridT& written, const GridT& back) {
    if (written.activeVoxelCount() != back.activeVoxelCount()) return false;
    auto acc = back.getConstAccessor();
    for (auto it = written.cbeginValueOn(); it; ++it) {
        if (it.isVoxelValue()) {
            if (!acc.isValueOn(it.getCoord()) || !(acc.getValue(it.getCoord()) == *it)) return false;
            continue;
        }
        const openvdb::CoordBBox tile = it.getBoundingBox();  // an active tile: every voxel of it
        for (auto c = tile.begin(); c; ++c)
            if (!acc.isValueOn(*c) || !(acc.getValue(*c) == *it)) return false;
    }
    return true;  // equal counts and written's active set inside back's: the same set
}

/// Reads every grid of the written file back and compares it with what was written. io::File
/// writes through its own std::ofstream and never checks it, so a full disk or a file-size limit
/// leaves a short file behind a successful write(); only reading it all back shows that. Empty
/// string: the file is whole; else what is wrong.
std::string verify_vdb(const fs::path& file_path, const openvdb::GridPtrVec& grids) {
    try {
        openvdb::io::File file(file_path.string());
        file.open(false);  // no delayed loading: every buffer is read now
        for (const auto& g : grids) {
            if (!file.hasGrid(g->getName())) return "grid '" + g->getName() + "' is missing";
            const openvdb::GridBase::Ptr back = file.readGrid(g->getName());
            bool same = false;
            if (auto f = openvdb::gridConstPtrCast<openvdb::FloatGrid>(g)) {
                const auto fb = openvdb::gridPtrCast<openvdb::FloatGrid>(back);
                same = fb && same_active_values(*f, *fb);
            } else if (auto v = openvdb::gridConstPtrCast<openvdb::Vec3SGrid>(g)) {
                const auto vb = openvdb::gridPtrCast<openvdb::Vec3SGrid>(back);
                same = vb && same_active_values(*v, *vb);
            }
            if (!same) return "grid '" + g->getName() + "' reads back different";
        }
        file.close();
    } catch (const std::exception& e) {
        return e.what();
    }
    return {};
}

template <class GridT>
void read_dense(const GridT& grid, VdbGrid& out, std::size_t comps) {
    using ValueT = typename GridT::ValueType;
    out.components = comps;
    const openvdb::CoordBBox bb = grid.evalActiveVoxelBoundingBox();
    out.active_voxels = static_cast<std::size_t>(grid.activeVoxelCount());
    const openvdb::Vec3d vs = grid.transform().voxelSize();
    const openvdb::Vec3d t = grid.transform().indexToWorld(openvdb::Vec3d(0, 0, 0));
    out.voxel_size = {vs.x(), vs.y(), vs.z()};
    out.translation = {t.x(), t.y(), t.z()};
    for (auto it = grid.beginMeta(); it != grid.endMeta(); ++it) out.metadata.emplace_back(it->first, it->second->str());
    if (bb.empty()) return;
    const openvdb::Coord d = bb.dim();
    out.size_xyz = {static_cast<std::size_t>(d.x()), static_cast<std::size_t>(d.y()), static_cast<std::size_t>(d.z())};
    out.index_min = {bb.min().x(), bb.min().y(), bb.min().z()};
    std::vector<ValueT> dense_data(out.size_xyz[0] * out.size_xyz[1] * out.size_xyz[2], grid.background());
    openvdb::tools::Dense<ValueT, openvdb::tools::LayoutXYZ> dense(bb, dense_data.data());
    openvdb::tools::copyToDense(grid, dense);
    out.data_zyx.resize(dense_data.size() * comps);
    for (std::size_t k = 0; k < dense_data.size(); ++k) {
        if constexpr (std::is_same_v<ValueT, float>) {
            out.data_zyx[k] = dense_data[k];
        } else {
            for (std::size_t c = 0; c < 3; ++c) out.data_zyx[3 * k + c] = dense_data[k][static_cast<int>(c)];
        }
    }
}

}  // namespace

VdbExportReport export_vdb(const float* data, std::array<std::size_t, 3> n, const Aabb& box, const fs::path& path,
                           const VdbExportOptions& opt, const float* gradient) {
    const auto t0 = std::chrono::steady_clock::now();
    if (n[0] == 0 || n[1] == 0 || n[2] == 0)
        throw_error<ShapeError>(kWhere, ": size_xyz is ", n[0], " x ", n[1], " x ", n[2], "; expected every size >= 1");
    if (n[0] > (1u << 30) || n[1] > (1u << 30) || n[2] > (1u << 30))
        throw_error<ShapeError>(kWhere, ": size_xyz ", n[0], " x ", n[1], " x ", n[2], " exceeds OpenVDB's index range");
    std::array<double, 3> h{};
    for (int a = 0; a < 3; ++a) {
        const auto ua = static_cast<std::size_t>(a);
        h[ua] = (box.hi[ua] - box.lo[ua]) / static_cast<double>(n[ua]);
        if (!(h[ua] > 0.0) || !std::isfinite(h[ua]))
            throw_error<GeometryError>(kWhere, ": box [", box.lo[ua], ", ", box.hi[ua], "] along axis ", "xyz"[a],
                                       " gives voxel size ", h[ua], "; expected hi > lo (finite)");
    }
    if (!(opt.world_scale > 0.0) || !std::isfinite(opt.world_scale))
        throw_error<InvalidArgument>(kWhere, ": world_scale is ", opt.world_scale, "; expected a finite value > 0");
    if (!(opt.tolerance >= 0.0) || !std::isfinite(opt.value_scale))
        throw_error<InvalidArgument>(kWhere, ": tolerance ", opt.tolerance, " / value_scale ", opt.value_scale,
                                     "; expected tolerance >= 0 and a finite scale");
    if (opt.grid_name.empty() || (opt.with_gradient && (opt.gradient_name.empty() || opt.gradient_name == opt.grid_name)))
        throw_error<InvalidArgument>(kWhere, ": grid names '", opt.grid_name, "' and '", opt.gradient_name,
                                     "'; expected two different, non-empty names");
    const fs::path parent = fs::absolute(path).parent_path();
    std::error_code ec;
    if (!fs::is_directory(parent, ec))
        throw_error<IoError>(kWhere, ": folder '", parent.string(), "' of '", path.string(), "' does not exist");
    const std::size_t count = n[0] * n[1] * n[2];
    // In floats per voxel: the cleaned copy (1) plus OpenVDB's tree (~1 plus node overhead), and the
    // largest grid read back by the write check (~1); with gradients also their copy (3), their
    // tree (3) and, read back, the gradient grid (3) instead of the density.
    check_allocation(kWhere, static_cast<double>(count) * sizeof(float) * (opt.with_gradient ? 11.0 : 3.5));
    init_openvdb();

    VdbExportReport rep;
    rep.voxels = count;
    // Clean values: NaN -> background (inactive), optional clamp, scale.
    std::vector<float> v(count);
    std::size_t nan_count = 0, clamped = 0;
    {
        std::mutex mu;
        tbb::parallel_for(tbb::blocked_range<std::size_t>(0, count, 1 << 16), [&](const tbb::blocked_range<std::size_t>& r) {
            std::size_t nn = 0, nc = 0;
            for (std::size_t k = r.begin(); k != r.end(); ++k) {
                float x = data[k];
                if (!std::isfinite(x)) {
                    ++nn;
                    x = 0.0f;
                } else if (opt.clamp_negative && x < 0.0f) {
                    ++nc;
                    x = 0.0f;
                }
                x = static_cast<float>(x * opt.value_scale);
                if (std::abs(x) <= opt.tolerance) x = 0.0f;
                v[k] = x;
            }
            std::lock_guard<std::mutex> lock(mu);
            nan_count += nn;
            clamped += nc;
        });
    }
    rep.nan_voxels = nan_count;
    rep.clamped_negative = clamped;

    // Index (i, j, k) -> world lo + (i + 0.5) h: scale by h, translate by lo + h / 2 (file units).
    const double s = opt.world_scale;
    openvdb::math::Mat4d mat = openvdb::math::Mat4d::identity();
    mat.setToScale(openvdb::Vec3d(h[0] * s, h[1] * s, h[2] * s));
    const openvdb::Vec3d t((box.lo[0] + 0.5 * h[0]) * s, (box.lo[1] + 0.5 * h[1]) * s, (box.lo[2] + 0.5 * h[2]) * s);
    mat.setTranslation(t);
    openvdb::math::Transform::Ptr xform = openvdb::math::Transform::createLinearTransform(mat);

    const openvdb::CoordBBox bbox(openvdb::Coord(0, 0, 0),
                                  openvdb::Coord(static_cast<int>(n[0]) - 1, static_cast<int>(n[1]) - 1, static_cast<int>(n[2]) - 1));
    openvdb::FloatGrid::Ptr grid = openvdb::FloatGrid::create(0.0f);
    {
        openvdb::tools::Dense<float, openvdb::tools::LayoutXYZ> dense(bbox, v.data());  // x fastest: [z][y][x]
        // Tolerance 0 here: values within tolerance were already set to the background.
        openvdb::tools::copyFromDense(dense, *grid, 0.0f);
    }
    openvdb::tools::prune(grid->tree());
    grid->setTransform(xform);
    grid->setName(opt.grid_name);
    grid->setGridClass(openvdb::GRID_FOG_VOLUME);
    grid->setSaveFloatAsHalf(false);
    rep.active_voxels = static_cast<std::size_t>(grid->activeVoxelCount());

    grid->insertMeta("d2vr_units", openvdb::StringMetadata("attenuation 1/mm times value_scale"));
    grid->insertMeta("d2vr_world_unit", openvdb::StringMetadata(s == 1.0 ? "mm" : "mm * " + std::to_string(s)));
    grid->insertMeta("d2vr_box_lo_mm", openvdb::Vec3DMetadata(openvdb::Vec3d(box.lo[0], box.lo[1], box.lo[2])));
    grid->insertMeta("d2vr_box_hi_mm", openvdb::Vec3DMetadata(openvdb::Vec3d(box.hi[0], box.hi[1], box.hi[2])));
    grid->insertMeta("d2vr_resolution", openvdb::Vec3IMetadata(openvdb::Vec3i(static_cast<int>(n[0]), static_cast<int>(n[1]),
                                                                              static_cast<int>(n[2]))));
    grid->insertMeta("d2vr_tolerance", openvdb::DoubleMetadata(opt.tolerance));
    grid->insertMeta("d2vr_value_scale", openvdb::DoubleMetadata(opt.value_scale));
    for (const auto& [key, value] : opt.metadata) grid->insertMeta(key, openvdb::StringMetadata(value));
    for (const auto& [key, value] : opt.metadata_numbers) grid->insertMeta(key, openvdb::DoubleMetadata(value));

    openvdb::GridPtrVec grids{grid};
    if (opt.with_gradient) {
        std::vector<float> own;
        const float* g = gradient;
        if (!g) {
            own = central_gradient(v.data(), n, h);  // of the cleaned, scaled values, per mm
            g = own.data();
        }
        // Per file unit: d/d(world) = (1 / world_scale) d/d(mm); given gradients are also scaled.
        const double gs = (gradient ? opt.value_scale : 1.0) / s;
        openvdb::Vec3SGrid::Ptr gg = openvdb::Vec3SGrid::create(openvdb::Vec3s(0.0f));
        gg->tree().topologyUnion(grid->tree());
        for (auto leaf = gg->tree().beginLeaf(); leaf; ++leaf)
            for (auto it = leaf->beginValueOn(); it; ++it) {
                const openvdb::Coord c = it.getCoord();
                const std::size_t idx = (static_cast<std::size_t>(c.z()) * n[1] + static_cast<std::size_t>(c.y())) * n[0] +
                                        static_cast<std::size_t>(c.x());
                const float* q = g + 3 * idx;
                auto fin = [&](float x) { return std::isfinite(x) ? static_cast<float>(x * gs) : 0.0f; };
                it.setValue(openvdb::Vec3s(fin(q[0]), fin(q[1]), fin(q[2])));
            }
        gg->setTransform(xform->copy());
        gg->setName(opt.gradient_name);
        gg->setVectorType(openvdb::VEC_COVARIANT);
        gg->setSaveFloatAsHalf(false);
        gg->insertMeta("d2vr_units", openvdb::StringMetadata("gradient of " + opt.grid_name + " per world unit"));
        grids.push_back(gg);
    }

    // Durably (atomic_file.hpp): a temporary beside the target, written by io::File (io::Stream
    // would write grid offsets 0, which io::File and Blender cannot read), fsync'd, read back
    // whole, then renamed over the target. Any failure leaves an existing file unchanged.
    detail::AtomicFile out(path, kWhere);
    try {
        openvdb::io::File file(out.file().path().string());
        file.write(grids);
        file.close();
    } catch (const openvdb::Exception& e) {
        if (const int err = out.file().probe_write_errno()) out.file().fail(err, "write");
        throw_error<IoError>(kWhere, ": writing '", path.string(), "' failed: ", e.what());
    }
    out.file().sync();
    if (const std::string wrong = verify_vdb(out.file().path(), grids); !wrong.empty()) {
        if (const int err = out.file().probe_write_errno()) out.file().fail(err, "write");
        throw_error<IoError>(kWhere, ": writing '", path.string(), "' failed: the file does not read back whole (",
                             wrong, "); expected every grid as written. Nothing was replaced");
    }
    out.commit();
    rep.path = path;
    rep.voxel_size = {h[0] * s, h[1] * s, h[2] * s};
    rep.translation = {t.x(), t.y(), t.z()};
    rep.box.lo = {box.lo[0] * s, box.lo[1] * s, box.lo[2] * s};
    rep.box.hi = {box.hi[0] * s, box.hi[1] * s, box.hi[2] * s};
    rep.file_bytes = fs::file_size(path, ec);
    rep.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    return rep;
}

namespace {
/// The options plus "d2vr_field" = the field's name (unless the caller set it).
VdbExportOptions with_field_name(const VdbExportOptions& options, const Field& field) {
    VdbExportOptions o = options;
    const bool given = std::any_of(o.metadata.begin(), o.metadata.end(), [](const auto& kv) { return kv.first == "d2vr_field"; });
    if (!given) o.metadata.emplace_back("d2vr_field", field.name());
    return o;
}
}  // namespace

VdbExportReport export_vdb(const GridField& grid, const fs::path& path, const VdbExportOptions& options) {
    return export_vdb(grid.data().data(), grid.size_xyz(), grid.bounds(), path, with_field_name(options, grid), nullptr);
}

VdbExportReport export_field_vdb(const Field& field, std::array<std::size_t, 3> n, const Aabb& box, const fs::path& path,
                                 const VdbExportOptions& options, const ProgressCallback& progress) {
    if (n[0] == 0 || n[1] == 0 || n[2] == 0)
        throw_error<ShapeError>(kWhere, ": size_xyz is ", n[0], " x ", n[1], " x ", n[2], "; expected every size >= 1");
    const std::size_t slice = n[0] * n[1], count = slice * n[2];
    check_allocation(kWhere, static_cast<double>(count) * sizeof(float) * (options.with_gradient ? 4.0 : 1.0));
    std::vector<float> values(count), grads(options.with_gradient ? 3 * count : 0);
    std::array<double, 3> h{};
    for (std::size_t a = 0; a < 3; ++a) h[a] = (box.hi[a] - box.lo[a]) / static_cast<double>(n[a]);
    for (std::size_t k = 0; k < n[2]; ++k) {
        std::vector<float> p(3 * slice);
        for (std::size_t j = 0; j < n[1]; ++j)
            for (std::size_t i = 0; i < n[0]; ++i) {
                float* q = p.data() + 3 * (j * n[0] + i);
                q[0] = static_cast<float>(box.lo[0] + (static_cast<double>(i) + 0.5) * h[0]);
                q[1] = static_cast<float>(box.lo[1] + (static_cast<double>(j) + 0.5) * h[1]);
                q[2] = static_cast<float>(box.lo[2] + (static_cast<double>(k) + 0.5) * h[2]);
            }
        field.values(p.data(), slice, values.data() + k * slice);
        if (options.with_gradient) field.gradients(p.data(), slice, grads.data() + 3 * k * slice);
        if (progress && !progress(static_cast<double>(k + 1) / static_cast<double>(n[2])))
            throw_error<Cancelled>(kWhere, ": cancelled at slice ", k + 1, " of ", n[2], "; nothing was written");
    }
    return export_vdb(values.data(), n, box, path, with_field_name(options, field),
                      options.with_gradient ? grads.data() : nullptr);
}

VdbGrid read_vdb_grid(const fs::path& path, const std::string& name) {
    init_openvdb();
    std::error_code ec;
    if (!fs::exists(path, ec)) throw_error<IoError>("read_vdb_grid: '", path.string(), "' does not exist");
    VdbGrid out;
    try {
        openvdb::io::File file(path.string());
        file.open();
        if (!file.hasGrid(name)) {
            std::string names;
            for (auto it = file.beginName(); it != file.endName(); ++it) names += (names.empty() ? "" : ", ") + *it;
            throw_error<IoError>("read_vdb_grid: '", path.string(), "' has no grid '", name, "'; expected one of ", names);
        }
        auto base = file.readGrid(name);
        file.close();
        if (auto grid = openvdb::gridPtrCast<openvdb::FloatGrid>(base)) {
            read_dense(*grid, out, 1);
        } else if (auto vgrid = openvdb::gridPtrCast<openvdb::Vec3SGrid>(base)) {
            read_dense(*vgrid, out, 3);
        } else {
            throw_error<IoError>("read_vdb_grid: grid '", name, "' of '", path.string(), "' is ", base->valueType(),
                                 "; expected a float or vec3s grid");
        }
    } catch (const openvdb::Exception& e) {
        throw_error<IoError>("read_vdb_grid: '", path.string(), "' cannot be read: ", e.what());
    }
    return out;
}

}  // namespace d2vr
