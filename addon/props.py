# SPDX-License-Identifier: GPL-3.0-or-later
"""Properties of D2VR objects (Object.d2vr) and scenes (Scene.d2vr).

Only settings live here (they are saved in the .blend); the data they describe is cached in
memory by cache.py and re-made from `source` when a file is reopened.
"""
from __future__ import annotations

import bpy
from bpy.props import (BoolProperty, EnumProperty, FloatProperty, FloatVectorProperty, IntProperty,
                       IntVectorProperty, PointerProperty, StringProperty)

from . import native


def enum_items(kind: str) -> list:
    """EnumProperty items of a d2vr enumeration, read from its C++ table (d2vr.enum_items): the
    identifiers are the names in upper case ('catmull-rom' -> 'CATMULL_ROM'), and
    d2vr.enum_name(kind, identifier) gives the name back."""
    return [tuple(item) for item in native.module().enum_items(kind)]


MODES = enum_items("RenderMode")
FILTERS = enum_items("FilterWindow")
INTERPOLATIONS = enum_items("Interpolation")
GRADIENTS = enum_items("GradientMethod")
#: Pre-processing settings, with the same names on the import operator and on Object.d2vr.
PREPROCESSING = ("center_mode", "center_px", "rotation", "use_crop", "crop_rows", "crop_cols", "bin",
                 "use_pixel_size", "pixel_size_mm")

ROTATIONS = [
    ("FILE", "From file", "The manifest's angles.direction (counterclockwise unless it says otherwise)"),
    ("COUNTERCLOCKWISE", "Counterclockwise", "Take the angles as they are (u = x cos t + y sin t)"),
    ("CLOCKWISE", "Clockwise", "The scanner turns the other way: negate the angles (else the volume is mirrored)"),
]
CENTER_MODES = [
    ("FILE", "From file", "Use the centre of rotation the manifest gives (or the detector middle)"),
    ("ESTIMATE", "Estimate", "Estimate it from opposite views (mirror match)"),
    ("MANUAL", "Manual", "Use the column given here"),
]
PREVIEW_SOURCES = [
    ("D2VR", "Projections", "Evaluate FBP from the filtered projections in the fragment shader (D2VR)"),
    ("GRID", "Grid", "Sample a 3-D texture of the FBP grid (baseline, for side-by-side comparison)"),
]
PREVIEW_QUALITIES = [
    ("DRAFT", "Draft", "Few slices at quarter resolution"),
    ("NORMAL", "Normal", "Slices one detector pixel apart, half resolution"),
    ("HIGH", "High", "Slices at half a detector pixel, full resolution"),
    ("CUSTOM", "Custom", "Use the slice count and resolution below"),
]
PHANTOMS = [
    ("MARSCHNER_LOBB", "Marschner-Lobb", "f_M = 6, alpha = 0.25"),
    ("SHEPP_LOGAN", "Shepp-Logan", "3-D modified Shepp-Logan head"),
]
SOURCE_KINDS = [
    ("FILE", "File", "A manifest, a folder holding manifest.json, or an HDF5 Data Exchange file"),
    ("PHANTOM", "Phantom", "A scan of an analytic phantom, made on load"),
]


def _redraw(self, context) -> None:
    for window in getattr(context.window_manager, "windows", ()):
        for area in window.screen.areas:
            if area.type in {"VIEW_3D", "PROPERTIES"}:
                area.tag_redraw()


class D2VR_PG_object(bpy.types.PropertyGroup):
    is_volume: BoolProperty(name="D2VR volume", default=False, options={"HIDDEN"})
    uid: StringProperty(name="Cache key", default="", options={"HIDDEN"})

    # Source and pre-processing (changing these re-loads the set on next use)
    source_kind: EnumProperty(name="Source kind", items=SOURCE_KINDS, default="FILE", update=_redraw,
                              description="Where the projections come from: a file or folder, or a scanned phantom")
    source: StringProperty(name="Source", subtype="FILE_PATH", update=_redraw,
                           description="Manifest, folder with manifest.json, or HDF5 file the projections are read from")
    phantom: EnumProperty(name="Phantom", items=PHANTOMS, default="MARSCHNER_LOBB", update=_redraw,
                          description="The analytic object the virtual scan is made of")
    phantom_views: IntProperty(name="Views", default=64, min=2, max=4096, update=_redraw,
                               description="Projections of the virtual scan, evenly over 180 degrees")
    phantom_size: IntProperty(name="Detector size", default=64, min=8, max=4096, update=_redraw,
                              description="Detector pixels across and along the axis")
    phantom_radius_mm: FloatProperty(name="Radius (mm)", default=10.0, min=1e-3, update=_redraw,
                                     description="Half-size of the phantom in millimetres")
    phantom_noise: FloatProperty(name="Photons", default=0.0, min=0.0, description="Poisson noise (0: none)",
                                 update=_redraw)
    phantom_margin: FloatProperty(name="Margin", default=1.1, min=1.0, max=4.0,
                                  description="The detector covers [-margin R, margin R] across and along z, so "
                                              "the phantom's edges lie inside the field's domain (as samples/render.py)",
                                  update=_redraw)
    center_mode: EnumProperty(name="Centre of rotation", items=CENTER_MODES, default="FILE", update=_redraw,
                              description="Detector column the rotation axis projects to (an error blurs the volume)")
    rotation: EnumProperty(name="Rotation", items=ROTATIONS, default="FILE", update=_redraw,
                           description="Which way the scanner turns (a wrong one mirrors the volume)")
    center_px: FloatProperty(name="Centre column", default=0.0,
                             description="Centre of rotation as a raw column index (pixel centres at integers)",
                             update=_redraw)
    use_crop: BoolProperty(name="Crop", default=False, update=_redraw,
                           description="Use only a block of detector rows and columns")
    crop_rows: IntVectorProperty(name="Rows", size=2, default=(0, 0), min=0, description="[first, end) raw rows",
                                 update=_redraw)
    crop_cols: IntVectorProperty(name="Columns", size=2, default=(0, 0), min=0,
                                 description="[first, end) raw columns", update=_redraw)
    bin: IntProperty(name="Bin", default=1, min=1, max=16, description="Bin pixels (rows and columns)",
                     update=_redraw)
    use_pixel_size: BoolProperty(name="Override pixel size", default=False, update=_redraw,
                                 description="Use the pixel size below instead of the file's (files without one "
                                             "get 1 mm, so every size is in pixels)")
    pixel_size_mm: FloatVectorProperty(name="Pixel size (mm)", size=2, default=(1.0, 1.0), min=1e-9,
                                       precision=5, update=_redraw,
                                       description="Detector pixel width (columns) and height (rows) in mm, at the "
                                                   "rotation axis")

    # Field
    filter: EnumProperty(name="Filter", items=FILTERS, default="RAM_LAK", update=_redraw,
                         description="Reconstruction filter applied to each projection (smoother: less noise, less detail)")
    cutoff: FloatProperty(name="Cut-off", default=1.0, min=0.01, max=1.0,
                          description="Cut-off frequency as a fraction of Nyquist", update=_redraw)
    interpolation: EnumProperty(name="Interpolation", items=INTERPOLATIONS, default="LINEAR", update=_redraw,
                                description="How filtered projections are read between detector pixels")
    gradient: EnumProperty(name="Gradient", items=GRADIENTS, default="FINITE_DIFFERENCE", update=_redraw,
                           description="How surface normals (shading) are computed")

    # Rendering
    mode: EnumProperty(name="Mode", items=MODES, default="DVR", update=_redraw,
                       description="What a ray shows: a surface, the transfer function, its maximum or its integral")
    iso_value: FloatProperty(name="Iso value (1/mm)", default=0.5, precision=6, step=0.01, update=_redraw,
                             description="Attenuation (per mm) where the surface is; starts at the air/material "
                                         "threshold of the data")
    surface_color: FloatVectorProperty(name="Surface colour", subtype="COLOR", size=3, default=(0.9, 0.9, 0.9),
                                       description="Colour of the isosurface",
                                       min=0.0, max=1.0, update=_redraw)
    shade: BoolProperty(name="Shade", default=True, description="Light the surface (Blinn-Phong with the field's "
                        "gradient); off: flat colour", update=_redraw)
    transfer: PointerProperty(name="Transfer function", type=bpy.types.Texture,
                              description="Texture whose colour ramp is the transfer function (alpha = opacity)")
    tf_vmin: FloatProperty(name="From (1/mm)", default=0.0, precision=6, step=0.01, update=_redraw,
                           description="Attenuation (per mm) at the left end of the ramp")
    tf_vmax: FloatProperty(name="To (1/mm)", default=1.0, precision=6, step=0.01, update=_redraw,
                           description="Attenuation (per mm) at the right end of the ramp")
    tf_reference_mm: FloatProperty(name="Alpha per slab (mm)", default=0.0, min=0.0, precision=4, update=_redraw,
                                   description="The ramp's alpha is the opacity of a slab this thick, in mm (0: one "
                                               "detector pixel). Larger: more transparent. Import sets it so a "
                                               "typical ray through the material reaches 0.8 opacity")
    window: FloatVectorProperty(name="Window (1/mm)", size=2, default=(0.0, 1.0), precision=6, step=0.01,
                                description="Attenuation (per mm) shown black to white in MIP (equal: no window)",
                                update=_redraw)
    drr_window: FloatVectorProperty(name="Window (line integral)", size=2, default=(0.0, 1.0), precision=4,
                                    description="Line integrals (attenuation times length: the projections' own "
                                                "values) shown black to white in DRR (equal: no window)",
                                    update=_redraw)
    step_mm: FloatProperty(name="Step (mm)", default=0.0, min=0.0, precision=5, update=_redraw,
                           description="Distance between samples along a ray, in mm; 0: half a detector pixel. "
                                       "Smaller: slower, finer")
    octree_depth: IntProperty(name="Octree depth", default=0, min=0, max=10,
                              description="Min-max octree depth for empty-space skipping (0: automatic)",
                              update=_redraw)
    use_culling: BoolProperty(name="Empty-space skipping", default=True, update=_redraw,
                              description="Skip blocks that cannot contribute (a min-max octree of the field); "
                                          "same image, faster")

    # Viewport preview
    show_preview: BoolProperty(name="Preview", default=True, update=_redraw,
                               description="Draw the GPU slice preview in the 3D viewport")
    preview_source: EnumProperty(name="Preview source", items=PREVIEW_SOURCES, default="D2VR", update=_redraw,
                                 description="What the viewport preview samples")
    preview_quality: EnumProperty(name="Preview quality", items=PREVIEW_QUALITIES, default="NORMAL",
                                  update=_redraw, description="Slices and resolution of the viewport preview")
    preview_slices: IntProperty(name="Slices", default=128, min=2, max=4096, update=_redraw,
                                description="Slices through the box (Custom quality)")
    preview_resolution: FloatProperty(name="Resolution", default=0.5, min=0.05, max=1.0, subtype="FACTOR",
                                      update=_redraw, description="Fraction of the viewport's pixels (Custom quality)")
    preview_orbit_views: IntProperty(name="Views while orbiting", default=32, min=0,
                                     description="Views summed while the view moves (0: all)", update=_redraw)
    preview_grid_size: IntProperty(name="Grid size", default=64, min=8, max=512, update=_redraw,
                                   description="Voxels per axis of the grid the Grid preview samples")

    # Grid export (OpenVDB) and comparison
    vdb_resolution: IntProperty(name="Grid resolution", default=128, min=8, max=1024,
                                description="Voxels per axis of the exported FBP grid")
    vdb_path: StringProperty(name="VDB file", subtype="FILE_PATH", default="",
                             description="The last exported .vdb file")
    vdb_object: PointerProperty(name="Volume object", type=bpy.types.Object,
                                description="The Volume object showing the exported grid")

    # Read-only information (shown in the panel)
    info: StringProperty(name="Info", default="", description="Summary of the last load (read only)")


class D2VR_PG_scene(bpy.types.PropertyGroup):
    compare_samples: IntProperty(name="Cycles samples", default=16, min=1,
                                 description="Cycles samples of the grid DVR side of a comparison")
    last_compare: StringProperty(name="Last comparison", default="",
                                 description="Times and RMS differences of the last Compare (read only)")
    render_max_px: IntProperty(name="Image size cap (px)", default=1024, min=0, max=16384,
                               description="Render image and Compare render at the scene's resolution times its "
                                           "percentage, scaled down so the longer side is at most this (0: no cap). "
                                           "F12 renders the full size")
    coarse_first: BoolProperty(name="Coarse image first", default=True,
                               description="F12 shows an image from every 4th pixel (about 1/16 of the rays) "
                                           "before the full render, for renders of 512 x 512 pixels and more (not in background mode)")
    pixel_stride: IntProperty(name="Pixel stride", default=1, min=1, max=16,
                              description="Draft renders: cast every n-th pixel, cast in full only the blocks whose "
                                          "corners differ by more than the threshold and interpolate the rest "
                                          "(1: every pixel, the exact image)")
    refine_threshold: FloatProperty(name="Refine threshold", default=1.0 / 64.0, min=0.0, max=1.0, precision=4,
                                    description="Pixel stride > 1: a block whose corners differ by more than this "
                                                "in some RGBA channel is cast in full (1/255 is one 8-bit level)")


classes = (D2VR_PG_object, D2VR_PG_scene)


def register_extra() -> None:
    bpy.types.Object.d2vr = PointerProperty(type=D2VR_PG_object)
    bpy.types.Scene.d2vr = PointerProperty(type=D2VR_PG_scene)


def unregister_extra() -> None:
    del bpy.types.Scene.d2vr
    del bpy.types.Object.d2vr


def mode_name(p) -> str:
    """The d2vr name of the object's mode ('ISO' -> 'iso')."""
    return native.module().enum_name("RenderMode", p.mode)


def mode_window(p) -> tuple[float, float]:
    """The value window of the object's mode: DRR's is in line-integral units, MIP's in field units."""
    w = p.drr_window if p.mode == "DRR" else p.window
    return float(w[0]), float(w[1])
