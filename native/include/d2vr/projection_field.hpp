// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// D2VR: the field f(x) = sum_i w_i Q_i(M_i x) evaluated straight from the filtered projections,
// with gradients either as central differences of f itself, one detector pixel each way (the
// seed's Newton quotients, the default), or from the projections' derivatives,
//   grad f(x) = sum_i w_i (dQ_i/du grad u_i + dQ_i/dv grad v_i)   (spectral).
// The spectral form is exact for band-limited data but rings along the whole detector row at
// edges (the ramp times i2 pi nu is cut off hard at Nyquist); on Marschner-Lobb, whose cylinder
// wall is a jump, its normals are 13-17 deg off against 1.8-2.5 deg for finite differences, so
// finite differences are the default (docs/error_vs_time.md).
// Cone beam (projective views): f(x) = sum_i w_i Q_i(u_i, v_i) / w_i(x)^2 with u = (a.x)/w,
// v = (b.x)/w and Q_i the FDK-weighted, ramp-filtered rows (fdk_weights.hpp); finite-difference
// gradients step one isocentre pitch (du SOD / SDD); spectral gradients are refused.
// Domain: the points every view sees (u in [0, U], v in [0, V] on every detector, w > 0); outside
// it the value and gradient are NaN. Sums over views run in float blocks flushed into double, so large K
// stays accurate (tested against a double reference at K = 4096).
#include <d2vr/enum_table.hpp>
#include <d2vr/field.hpp>
#include <d2vr/filter.hpp>
#include <d2vr/interpolation.hpp>
#include <d2vr/projection_set.hpp>
#include <d2vr/view_domain.hpp>

#include <algorithm>
#include <memory>
#include <vector>

namespace d2vr {

/// How ProjectionField computes gradients.
enum class GradientMethod {
    spectral,           ///< dQ/du exact in frequency domain, dQ/dv from the kernel's derivative
    finite_difference,  ///< central differences of f, one detector pixel each way (seed; default)
};
template <>
struct EnumTable<GradientMethod> {
    static constexpr std::string_view what = "gradient method", python_name = "GradientMethod",
                                      glsl_prefix = "D2VR_GRADIENT";
    static constexpr std::array entries{
        EnumEntry<GradientMethod>{GradientMethod::spectral, "spectral", "Spectral",
                                  "dQ/du from the frequency domain, dQ/dv from the kernel derivative (exact on "
                                  "smooth data, rings at edges)",
                                  "projection"},
        EnumEntry<GradientMethod>{GradientMethod::finite_difference, "finite-difference", "Finite difference",
                                  "Central differences of f, one detector pixel each way (the seed's method; clean "
                                  "normals at edges)",
                                  "fd"},
    };
};

/// The number format of ProjectionField's sampling tables.
enum class TableStorage {
    float32,  ///< IEEE single (the default)
    float16,  ///< IEEE half, per view scaled by a power of two (exact) so its largest |Q| is 2^15:
              ///< half the memory, a relative rounding of at most 2^-11 per stored value
};
template <>
struct EnumTable<TableStorage> {
    static constexpr std::string_view what = "ProjectionFieldOptions.storage", python_name = "TableStorage",
                                      glsl_prefix = "";
    static constexpr std::array entries{
        EnumEntry<TableStorage>{TableStorage::float32, "float32", "Float32",
                                "Sampling tables in IEEE single precision", "float single f32"},
        EnumEntry<TableStorage>{TableStorage::float16, "float16", "Float16",
                                "Sampling tables in IEEE half precision: half the memory, relative rounding "
                                "2^-11 per value (docs/memory_model.md)",
                                "half f16"},
    };
};

/// Options of a ProjectionField.
struct ProjectionFieldOptions {
    FilterOptions filter;                         ///< window and cut-off (derivative set as needed)
    Interpolation interpolation = Interpolation::linear;
    GradientMethod gradient = GradientMethod::finite_difference;
    bool with_gradients = false;  ///< make dQ/du now; otherwise gradients() makes it on first use
    TableStorage storage = TableStorage::float32;  ///< number format of the sampling tables
};

/// Sampling tables of one view: Q (and dQ/du) with aprons; what the octree and GPU upload read.
/// With float16 storage q and dq_du point at a float copy of the view (the stored halves times
/// the view's scale, exactly what the sampler reads), which `decoded` keeps alive.
struct ViewTable {
    const float* q = nullptr;      ///< rows_padded x pitch floats
    const float* dq_du = nullptr;  ///< same layout or null
    std::size_t pitch = 0;         ///< floats per row
    std::size_t rows_padded = 0;
    std::size_t apron_u = 0, apron_v = 0;  ///< stored column c <-> detector column c - apron_u
    std::shared_ptr<const std::vector<float>> decoded;  ///< float16 storage: owns q and dq_du
};

/// The memory model of a ProjectionField, in bytes: what it holds and what its build holds at its
/// peak. One formula (ProjectionField::estimate_bytes) serves the constructor's allocation check,
/// memory_bytes, Python's ProjectionField.estimate_bytes and docs/memory_model.md. With
/// P = cols + 2 filter.apron (column aprons), R = rows + 2 kApronV (kApronV = 3 replicated rows
/// above and below) and e = 4 (float32) or 2 (float16) bytes per stored value:
struct ProjectionFieldBytes {
    double tables = 0;             ///< Q: views R P e
    double derivative_tables = 0;  ///< dQ/du (spectral gradients; made now or on first use): views R P e
    double retained_set = 0;       ///< private copy of the set kept for dQ/du on demand: views rows cols 4
    double clip = 0;               ///< clip_ray's coefficients: 8 (12 for cone beam) doubles per view
    double filter_block = 0;       ///< transient: filter_views' block of B views, B rows P 4 (x2 with
                                   ///< dQ/du made now), plus for float16 a float layout B R P 4
    double per_view_held = 0;      ///< held() / views
    /// What the field holds once built with its gradient tables made (tables, derivative tables,
    /// retained set until the derivative is made, clip coefficients).
    double held() const { return tables + derivative_tables + retained_set + clip; }
    /// What the constructor's build holds at its peak (derivative tables only where made now).
    double build_peak(bool derivative_now) const {
        return tables + (derivative_now ? derivative_tables : 0.0) + retained_set + clip + filter_block;
    }
};

/// The D2VR field of a projection set.
class ProjectionField final : public Field {
public:
    /// Filters the set into sampling tables. The set itself is kept only where a later call needs
    /// it (spectral gradients made on demand: a copy here, shared with the caller by the
    /// shared_ptr form); finite-difference gradients never read it again.
    ProjectionField(const ProjectionSet& set, ProjectionFieldOptions options = {});
    /// As above, sharing the caller's set instead of copying it where it is kept.
    ProjectionField(std::shared_ptr<const ProjectionSet> set, ProjectionFieldOptions options = {});

    /// The memory model (ProjectionFieldBytes) of a field of `views` x `rows` x `cols` with
    /// `options`; `cone` for cone-beam sets; `set_shared`: the caller shares its set (no private
    /// copy is kept). Throws InvalidArgument for options the constructor refuses (apron < 3).
    static ProjectionFieldBytes estimate_bytes(std::size_t views, std::size_t rows, std::size_t cols,
                                               const ProjectionFieldOptions& options, bool cone = false,
                                               bool set_shared = false);
    /// The same for `set`.
    static ProjectionFieldBytes estimate_bytes(const ProjectionSet& set, const ProjectionFieldOptions& options,
                                               bool set_shared = false);

    void values(const float* p_world, std::size_t n, float* out) const override;
    void gradients(const float* p_world, std::size_t n, float* out) const override;
    Aabb bounds() const override { return m_bounds; }
    bool clip_ray(const std::array<double, 3>& o, const std::array<double, 3>& d, double& t0,
                  double& t1) const override;
    /// The domain as geometry alone (what clip_ray clips with).
    const ViewDomain& domain() const { return m_domain; }
    double lookups_per_value() const override;
    double sampling_pitch_mm() const override { return std::min(m_du_mm, m_dv_mm); }
    /// Steps of the finite-difference gradient along x, y, z in mm (one detector column, column,
    /// row), so the GPU preview takes the same differences.
    std::array<double, 3> finite_difference_steps_mm() const { return {m_du_mm, m_du_mm, m_dv_mm}; }
    std::string name() const override;

    /// D2VR bounds its range over boxes: sum_i w_i min/max of Q_i over the box's footprint
    /// (projection_field_bounds.cpp).
    bool has_range_bounds() const override { return true; }
    std::array<float, 2> range_over(const Aabb& box) const override;
    void range_over_cells(const CellLattice& cells, float* lo, float* hi,
                          const ProgressCallback& progress = {}) const override;
    /// First-order leaf bounds (projection_field_bounds.cpp): linear interpolation, parallel
    /// beam, leaves of at most a few detector pixels; false otherwise.
    bool tighten_cells(const CellLattice& cells, float* lo, float* hi,
                       const ProgressCallback& progress = {}) const override;
    /// View stages (Field::view_stages) after every quarter of the views, rounded to the
    /// sampler's 32-view blocks (so the partial sums are the full sum's, bit for bit): parallel
    /// beam, linear float32 tables, AVX2 builds and more than 32 views; empty otherwise.
    const std::vector<std::size_t>& view_stages() const override { return m_view_stages; }
    void range_over_cells_staged(const CellLattice& cells, float* lo, float* hi, std::int16_t* rest,
                                 float* rest_scale, const ProgressCallback& progress = {}) const override;
    double values_sided(const float* p_world, std::size_t n, const float* rest, const ValueClasses& classes,
                        float* out) const override;
    /// 1 detector pixel: the bounds are sums over views and tighten only with small footprints.
    double octree_leaf_texels() const override { return 1.0; }
    /// Cone beam: each leaf's footprint is a rectangle scanned per view: ~50 ns per leaf and view
    /// at depth 6, against ~2.5 ns for the parallel slab tables in the same run (290 views).
    double octree_leaf_cost() const override { return m_projective ? 20.0 : 1.0; }
    /// Spectral: makes dQ/du (ensure_gradients); finite differences need nothing.
    GradientPreparation prepare_gradients() const override;

    /// Whether every view maps z alone to the same detector row v (parallel beam about z): then
    /// a z-slice reads one blended row per view, the fast path of `values_on_slice`.
    bool shares_rows() const { return m_shares_rows; }
    bool has_fast_slices() const override { return m_shares_rows; }
    /// f on the nx x ny lattice (x0 + i dx, y0 + j dy, z) of one z-slice, out[j * nx + i] (the
    /// classic FBP loop: per view, blend the rows at v(z) once, then 1-D interpolation along u,
    /// incremental across x). Same values as `values` (NaN outside coverage); for any geometry.
    void values_on_slice(double z, std::size_t nx, std::size_t ny, double x0, double dx, double y0, double dy,
                         float* out) const override;

    /// Fraction of views whose detector sees each point (1 inside the domain).
    void coverage(const float* p_world, std::size_t n, float* out) const;

    /// Whether the views are projective (cone beam: u = uw / w, the FDK weight 1 / w^2 per sample).
    bool projective() const { return m_projective; }
    std::size_t views() const { return m_views; }
    std::size_t rows() const { return m_rows; }
    std::size_t cols() const { return m_cols; }
    const std::vector<ViewMatrix>& matrices() const { return m_matrices; }
    const std::vector<float>& weights() const { return m_weights; }
    const ProjectionFieldOptions& options() const { return m_options; }
    /// Whether dQ/du is present (made on demand by gradients() or ensure_gradients()).
    bool has_gradients() const;
    /// Makes the derivative projections now (thread-safe, idempotent).
    void ensure_gradients() const;
    /// Sampling table of view i (coefficients if B-spline: the prefiltered values). float16 storage
    /// decodes the view into a copy the ViewTable owns; with_derivative = false leaves dq_du null
    /// (nothing decoded for it: callers that read Q only, such as the octree bounds).
    ViewTable view_table(std::size_t i, bool with_derivative = true) const;
    /// Whether the field keeps its projection set (spectral gradients not made yet), and the bytes
    /// it holds in all (tables, plus the set where it is a private copy, plus clip coefficients).
    bool retains_set() const { return m_set != nullptr; }
    std::size_t memory_bytes() const;

private:
    struct Tables;
    ProjectionField(const ProjectionSet& set, std::shared_ptr<const ProjectionSet> shared, ProjectionFieldOptions options);
    void build_tables(Tables& t, const ProjectionSet& set) const;
    std::vector<std::size_t> stages_for_options() const;  // the view_stages() rule

    std::size_t m_views, m_rows, m_cols;
    std::vector<ViewMatrix> m_matrices;
    std::vector<float> m_weights;
    ProjectionFieldOptions m_options;
    Aabb m_bounds;
    bool m_projective = false;  // cone beam: ProjectiveView everywhere (projection_model.hpp)
    double m_du_mm = 1.0, m_dv_mm = 1.0;
    bool m_shares_rows = false;
    bool m_separates_z = false;  // parallel beam about z: u from x, y and v from z alone (the octree's slabs)
    std::vector<std::size_t> m_view_stages;  // view_stages(): stages_for_options(), made once
    std::shared_ptr<const ProjectionSet> m_set;  // kept only to make dQ/du on demand (else null)
    bool m_set_is_copy = false;                  // m_set is ours alone (counted in memory_bytes)
    std::shared_ptr<Tables> m_tables;
    ViewDomain m_domain;  // clip_ray: the points every view sees (view_domain.hpp)
};

}  // namespace d2vr
