// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// Pixel-stride rendering (RenderSettings::pixel_stride > 1): rays are cast on a lattice of every
// s-th pixel (plus the last row and column, so every block has four corners); a block whose four
// corners differ by more than RenderSettings::refine_threshold in some RGBA channel (premultiplied,
// so a hit next to a miss always differs by its alpha) is then cast in full, and the pixels of the
// other blocks are the bilinear interpolation of their corners. Lattice and refined pixels are the
// full render's pixels exactly (the same rays); only interpolated pixels differ, where the image
// varies less than the threshold across the block (or a detail lies wholly inside a block: the
// stride bounds the size of what can be missed).
#include "tile_walker.hpp"

#include <cstdint>
#include <vector>

namespace d2vr::detail {

/// The pixels a W x H mask marks, as one tile per tile_size^2 square of the image that holds any:
/// the rays of a tile stay as coherent as a full render's (a list in block order scatters them
/// over the image: 20-30 % slower per ray). The tiles' lists live in *this until the next call.
class PixelTiles {
public:
    std::vector<TileRect> of(const unsigned char* mask, std::size_t width, std::size_t height, std::size_t tile_size);

private:
    std::vector<std::uint32_t> m_list;
};

class PixelLattice {
public:
    PixelLattice(std::size_t width, std::size_t height, std::size_t stride);

    /// Lattice coordinates along an axis of n pixels: every s-th, plus the last (n - 1).
    static std::size_t points_along(std::size_t n, std::size_t s);

    /// The lattice pixels, in tiles of tile_size^2 lattice points (their lists live in *this).
    std::vector<TileRect> lattice_tiles(std::size_t tile_size);
    /// After the lattice pixels are rendered into `img`: the other pixels of every block to refine,
    /// one tile per tile_size^2 square of the image (lists in *this). threshold < 0: refine none.
    std::vector<TileRect> refine_tiles(const RenderImage& img, double threshold, std::size_t tile_size);
    /// Sets mask[p] = v at the lattice pixels.
    void mark_lattice(unsigned char* mask, unsigned char v) const;
    /// Every pixel not on the lattice, one tile per tile_size^2 square (lists in *this).
    std::vector<TileRect> rest_tiles(std::size_t tile_size);
    /// Per pixel off the lattice: the smallest of its block's four corner values (value[p] at the
    /// lattice pixels; a seeded MIP's floors).
    void corner_minimum(const float* value, float* out) const;
    /// Fills the pixels of the blocks not refined from their corners (rgba, and depth if present).
    void interpolate(RenderImage& img) const;

    std::size_t lattice_pixels() const { return m_nx * m_ny; }
    std::size_t blocks() const { return m_bx * m_by; }
    std::size_t blocks_refined() const { return m_blocks_refined; }
    std::size_t pixels_refined() const { return m_pixels_refined; }
    std::size_t pixels_interpolated() const { return m_w * m_h - lattice_pixels() - pixels_refined(); }

private:
    // Block (a, b) spans columns m_xs[a] .. m_xs[a + 1] and rows m_ys[b] .. m_ys[b + 1] (corners
    // included); it owns its non-lattice pixels x in [xs[a], xs[a + 1]) (the last block column
    // also xs[a + 1]), y alike.
    struct Block {
        std::size_t xa, xb, ya, yb, x_end, y_end;
        std::size_t corner(int k, std::size_t w) const { return (k & 2 ? yb : ya) * w + (k & 1 ? xb : xa); }
    };
    Block block(std::size_t a, std::size_t b) const {
        return {m_xs[a], m_xs[a + 1], m_ys[b], m_ys[b + 1], a + 2 == m_xs.size() ? m_xs[a + 1] + 1u : m_xs[a + 1],
                b + 2 == m_ys.size() ? m_ys[b + 1] + 1u : m_ys[b + 1]};
    }
    // f(x, y) for every pixel block (a, b) owns that is not one of its corners.
    template <class F>
    void each_owned_pixel(const Block& k, F&& f) const {
        for (std::size_t y = k.ya; y < k.y_end; ++y)
            for (std::size_t x = k.xa; x < k.x_end; ++x)
                if (!((x == k.xa || x == k.xb) && (y == k.ya || y == k.yb))) f(x, y);
    }
    std::size_t m_w, m_h, m_nx, m_ny, m_bx, m_by, m_blocks_refined = 0, m_pixels_refined = 0;  // m_nx, m_ny: distinct lattice columns, rows
    std::vector<std::uint32_t> m_xs, m_ys, m_lattice;
    std::vector<unsigned char> m_refined;  // per block
    PixelTiles m_tiles;                    // the lists of refine_tiles, rest_tiles
};

}  // namespace d2vr::detail
