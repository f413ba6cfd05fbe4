// SPDX-License-Identifier: GPL-3.0-or-later
#pragma once
// The passes of one render over the image's pixels (renderer.cpp calls this once):
//  - every pixel at once, tile by tile (the plain render);
//  - a pixel-stride draft (pixel_lattice.hpp): the lattice, the blocks to refine, interpolation;
//  - a seeded MIP (culling with an octree): rays on a coarse lattice first (every 8th pixel),
//    then every 4th pixel, then the rest, each ray starting with the smallest maximum of its
//    block's corners on the coarser lattice as a floor under which octree nodes are culled at
//    once. A ray that does not beat its floor is cast again, starting from the maximum it found
//    (a sample of the ray, so that cast culls exactly as an unseeded one does). The image is the
//    unseeded render's bit for bit: a node skipped under the floor holds values <= floor <
//    the ray's maximum (mip_integrator.hpp). Drafts seed their refinement from their lattice.
#include "tile_walker.hpp"

#include <functional>
#include <string>
#include <vector>

namespace d2vr::detail {

struct PixelPasses {
    Counters total;
    std::size_t tiles = 0;
    std::uint64_t rays = 0, interpolated = 0, blocks = 0, blocks_refined = 0, recast = 0;
    std::string note;
};

/// Casts `tiles` with the render's integrator (render_rects), progress per tile rising to 1.
using CastTiles = std::function<Counters(const std::vector<TileRect>&, const ProgressCallback&)>;

/// Renders every pixel of `img` through `cast` (c's per-pixel MIP pointers are set and cleared
/// here). seed_mip: the render is a MIP that culls with an octree.
PixelPasses render_pixel_passes(TileContext& c, RenderImage& img, const RenderSettings& s, bool seed_mip,
                                const CastTiles& cast, const ProgressCallback& progress);

}  // namespace d2vr::detail
