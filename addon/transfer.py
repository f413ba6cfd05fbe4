# SPDX-License-Identifier: GPL-3.0-or-later
"""The transfer function of a D2VR object: a Blender colour ramp the user drags, read as an RGBA
LUT over [tf_vmin, tf_vmax] (alpha = opacity of a slab tf_reference_mm thick), and presets.

The ramp lives in a Texture datablock (Object.d2vr.transfer) because that is what
`layout.template_color_ramp` can edit. The LUT is sampled with ColorRamp.evaluate, so what the
user sees in the ramp widget (any interpolation mode) is what renders.
"""
from __future__ import annotations

import bpy

from . import native

LUT_SIZE = 256

# Presets: control points (position in [0, 1] of the window, r, g, b, alpha).
PRESETS = {
    "BONE": [(0.0, 0.0, 0.0, 0.0, 0.0), (0.45, 0.55, 0.35, 0.25, 0.0), (0.6, 0.9, 0.8, 0.65, 0.35),
             (1.0, 1.0, 1.0, 0.95, 0.9)],
    "SOFT_TISSUE": [(0.0, 0.0, 0.0, 0.0, 0.0), (0.2, 0.6, 0.2, 0.15, 0.0), (0.35, 0.85, 0.45, 0.35, 0.08),
                    (0.55, 0.95, 0.75, 0.6, 0.2), (1.0, 1.0, 1.0, 1.0, 0.5)],
    "CT_WINDOW": [(0.0, 0.0, 0.0, 0.0, 0.0), (1.0, 1.0, 1.0, 1.0, 0.5)],
}
PRESET_ITEMS = [
    ("BONE", "Bone", "Transparent below the upper half of the window, opaque ivory above"),
    ("SOFT_TISSUE", "Soft tissue", "Faint reddish low values, denser pale high values"),
    ("CT_WINDOW", "CT window", "Grey ramp over the window (opacity rising with the value)"),
]


def ensure_texture(obj):
    """The object's transfer-function texture, made (with the CT-window preset) if missing."""
    p = obj.d2vr
    tex = p.transfer
    if tex is None:
        tex = bpy.data.textures.new(f"{obj.name} transfer function", type="BLEND")
        tex.use_color_ramp = True
        p.transfer = tex
        apply_preset(tex, "CT_WINDOW")
    elif not tex.use_color_ramp:
        tex.use_color_ramp = True
    return tex


def apply_preset(tex, preset: str) -> None:
    """Replaces the ramp's elements by a preset's control points."""
    apply_points(tex, PRESETS[preset])


def apply_points(tex, points) -> None:
    """Replaces the ramp's elements by control points (position in [0, 1], r, g, b, alpha)."""
    ramp = tex.color_ramp
    ramp.interpolation = "LINEAR"
    ramp.color_mode = "RGB"
    elements = ramp.elements
    while len(elements) > 1:
        elements.remove(elements[-1])
    elements[0].position = points[0][0]
    elements[0].color = points[0][1:]
    for pt in points[1:]:
        e = elements.new(pt[0])
        e.color = pt[1:]


def lut(obj, n: int = LUT_SIZE) -> list[tuple[float, float, float, float]]:
    """The ramp sampled at n positions over [0, 1] (r, g, b, opacity)."""
    tex = ensure_texture(obj)
    ramp = tex.color_ramp
    return [tuple(ramp.evaluate(k / (n - 1))) for k in range(n)]


def ramp_signature(obj) -> tuple:
    """Cheap fingerprint of everything the LUT depends on (to notice edits of the ramp)."""
    p = obj.d2vr
    tex = p.transfer
    if tex is None:
        return (None,)
    ramp = tex.color_ramp
    els = tuple((round(e.position, 6),) + tuple(round(c, 6) for c in e.color) for e in ramp.elements)
    return (ramp.interpolation, ramp.color_mode, ramp.hue_interpolation, els, p.tf_vmin, p.tf_vmax,
            p.tf_reference_mm)


def reference_step_mm(obj, pixel_mm: float) -> float:
    r = obj.d2vr.tf_reference_mm
    return float(r) if r > 0 else float(pixel_mm)


def transfer_function(obj, pixel_mm: float):
    """A d2vr.TransferFunction of the object's ramp (opacity per reference step)."""
    d2vr = native.module()
    import numpy as np

    p = obj.d2vr
    table = np.asarray(lut(obj), dtype=np.float32)
    vmin, vmax = float(p.tf_vmin), float(p.tf_vmax)
    if not vmax > vmin:
        raise native.InvalidInput(f"D2VR transfer function of '{obj.name}': From ({vmin:g}) must be below To ({vmax:g})")
    return d2vr.TransferFunction.from_lut(table, vmin, vmax, unit="opacity_per_step",
                                          reference_step_mm=reference_step_mm(obj, pixel_mm))
