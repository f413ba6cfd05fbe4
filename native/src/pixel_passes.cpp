// SPDX-License-Identifier: GPL-3.0-or-later
// The passes of one render over the image's pixels (pixel_passes.hpp).
#include "pixel_passes.hpp"

#include "pixel_lattice.hpp"

#include <d2vr/error.hpp>

#include <algorithm>
#include <limits>

namespace d2vr::detail {

namespace {

constexpr float kNoValue = -std::numeric_limits<float>::infinity();
// The seeded MIP's lattices, coarse to fine. Measured on render_bench's MIP frame (seconds,
// samples): {8, 4} 0.588, 3.08 M; {4} 0.695, 3.21 M; {16, 4} 0.631; {8, 4, 2} 0.630, 3.03 M;
// {16, 8, 4, 2} 0.663, 3.00 M (finer levels take a few samples off but cast smaller, less
// coherent tiles). Floors between the corners' minimum and maximum cull more but recast more:
// mid-way 0.850 s, the maximum 0.932 s.
const std::vector<std::size_t> kSeedStrides{8, 4};

// The progress of the passes, each given its share of the pixels (unseeded rays weigh double:
// they take about twice the samples of a seeded one).
class PassProgress {
public:
    PassProgress(const ProgressCallback& p, std::vector<double> weights) : m_p(p) {
        double sum = 0;
        for (double w : weights) sum += w;
        double at = 0;
        for (double w : weights) m_ends.push_back(at += sum > 0 ? w / sum : 0.0);
        if (!m_ends.empty()) m_ends.back() = 1.0;
    }
    // The callback for pass k (0-based), or none.
    ProgressCallback pass(std::size_t k) {
        if (!m_p) return {};
        const double lo = k == 0 ? 0.0 : m_ends[k - 1], hi = m_ends[k];
        return [this, lo, hi](double f) {
            const double x = lo + (hi - lo) * f;
            if (!(x > m_last)) return true;  // nothing new to say (a pass of no width)
            m_last = x;
            return m_p(x);
        };
    }
    // Ends at 1 if the passes did not (a pass with no tiles never calls back).
    void finish() {
        if (m_p && m_last < 1.0 && !m_p(1.0))
            throw_error<Cancelled>("render: cancelled by the progress callback after the last pass");
    }

private:
    const ProgressCallback& m_p;
    std::vector<double> m_ends;
    double m_last = 0.0;
};

// Casts `tiles` and counts them into `out`.
void cast_counted(const CastTiles& cast, const std::vector<TileRect>& tiles, const ProgressCallback& progress,
                  PixelPasses& out) {
    out.total.add(cast(tiles, progress));
    out.tiles += tiles.size();
}

// Casts `tiles` with floors from `corners`' lattice (its corner values in `value`), then casts
// again the rays that did not beat their floor. Returns the number cast again.
std::uint64_t cast_seeded(TileContext& c, const PixelLattice& corners, const std::vector<TileRect>& tiles,
                          std::vector<float>& value, const CastTiles& cast, const ProgressCallback& progress,
                          PixelPasses& out) {
    const std::size_t n = value.size();
    std::vector<float> floor(n, kNoValue);
    corners.corner_minimum(value.data(), floor.data());
    std::vector<unsigned char> redo(n, 0);
    c.mip_value = value.data();
    c.mip_floor = floor.data();
    c.mip_redo = redo.data();
    cast_counted(cast, tiles, progress, out);
    c.mip_floor = nullptr;
    c.mip_redo = nullptr;
    std::uint64_t again = 0;
    for (unsigned char r : redo) again += r;
    if (again) {
        c.mip_start = value.data();  // the maximum the first cast found (kNoValue: none)
        PixelTiles lists;
        const std::vector<TileRect> t = lists.of(redo.data(), c.width, c.height, c.s->tile_size);
        cast_counted(cast, t, {}, out);
        c.mip_start = nullptr;
    }
    c.mip_value = nullptr;
    return again;
}

}  // namespace

PixelPasses render_pixel_passes(TileContext& c, RenderImage& img, const RenderSettings& s, bool seed_mip,
                                const CastTiles& cast, const ProgressCallback& progress) {
    const std::size_t W = img.width, H = img.height, ts = s.tile_size;
    PixelPasses out;
    if (s.pixel_stride <= 1 && !seed_mip) {
        const std::vector<TileRect> tiles = image_tiles(W, H, ts);
        cast_counted(cast, tiles, progress, out);
        out.rays = std::uint64_t(W) * H;
        out.note = std::to_string(tiles.size()) + " tiles of " + std::to_string(ts) + "x" + std::to_string(ts);
        return out;
    }
    std::vector<float> value(seed_mip ? W * H : 0, kNoValue);
    if (s.pixel_stride > 1) {
        // Draft: the lattice, the blocks to refine (seeded from the lattice for MIP), interpolation.
        PixelLattice lattice(W, H, s.pixel_stride);
        const double nl = double(lattice.lattice_pixels());
        PassProgress pp(progress, {2.0 * nl, std::max(0.0, double(W * H) - nl)});
        const std::vector<TileRect> coarse = lattice.lattice_tiles(ts);
        c.mip_value = seed_mip ? value.data() : nullptr;
        cast_counted(cast, coarse, pp.pass(0), out);
        c.mip_value = nullptr;
        const std::vector<TileRect> fine = lattice.refine_tiles(img, s.refine_threshold, ts);
        if (seed_mip && !fine.empty()) {
            out.recast = cast_seeded(c, lattice, fine, value, cast, pp.pass(1), out);
        } else if (!fine.empty()) {
            cast_counted(cast, fine, pp.pass(1), out);
        }
        pp.finish();
        lattice.interpolate(img);
        out.rays = lattice.lattice_pixels() + lattice.pixels_refined() + out.recast;
        out.interpolated = lattice.pixels_interpolated();
        out.blocks = lattice.blocks();
        out.blocks_refined = lattice.blocks_refined();
        out.note = "pixel stride " + std::to_string(s.pixel_stride) + ": " + std::to_string(lattice.lattice_pixels()) +
                   " lattice pixels, " + std::to_string(lattice.blocks_refined()) + " of " +
                   std::to_string(lattice.blocks()) + " blocks refined (" + std::to_string(lattice.pixels_refined()) +
                   " pixels), " + std::to_string(lattice.pixels_interpolated()) + " interpolated";
        if (seed_mip) out.note += "; seeded MIP: " + std::to_string(out.recast) + " recast";
        return out;
    }
    // Seeded MIP: every kSeedStrides[0]-th pixel unseeded, then each finer lattice's new pixels
    // seeded from the coarser one's corners, the rest of the image from the finest.
    std::vector<PixelLattice> levels;
    for (std::size_t st : kSeedStrides) levels.emplace_back(W, H, st);
    std::vector<std::vector<unsigned char>> fresh;  // per finer level: its pixels not on the coarser
    std::vector<double> weights{2.0 * double(levels[0].lattice_pixels())};
    double counted = double(levels[0].lattice_pixels());
    for (std::size_t k = 1; k < levels.size(); ++k) {
        std::vector<unsigned char> m(W * H, 0);
        levels[k].mark_lattice(m.data(), 1);
        levels[k - 1].mark_lattice(m.data(), 0);
        double n = 0;
        for (unsigned char x : m) n += x;
        weights.push_back(n);
        counted += n;
        fresh.push_back(std::move(m));
    }
    weights.push_back(std::max(0.0, double(W * H) - counted));
    PassProgress pp(progress, weights);
    const std::vector<TileRect> seeds = levels[0].lattice_tiles(ts);
    c.mip_value = value.data();
    cast_counted(cast, seeds, pp.pass(0), out);
    c.mip_value = nullptr;
    PixelTiles lists;
    for (std::size_t k = 1; k < levels.size(); ++k)
        out.recast += cast_seeded(c, levels[k - 1], lists.of(fresh[k - 1].data(), W, H, ts), value, cast, pp.pass(k), out);
    out.recast += cast_seeded(c, levels.back(), levels.back().rest_tiles(ts), value, cast, pp.pass(levels.size()), out);
    pp.finish();
    out.rays = std::uint64_t(W) * H + out.recast;
    out.note = std::to_string(out.tiles) + " tiles; seeded MIP: " + std::to_string(levels[0].lattice_pixels()) +
               " seed rays, " + std::to_string(out.recast) + " recast";
    return out;
}

}  // namespace d2vr::detail
