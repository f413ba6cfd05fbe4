# SPDX-License-Identifier: GPL-3.0-or-later
"""A Cycles/EEVEE volume material that shows an exported FBP grid through the same transfer
function as D2VR, so grid DVR in Cycles and D2VR agree up to sampling.

D2VR composites C += T (1 - exp(-sigma ds)) c, which is the exact emission-absorption integral
L = int T(s) sigma(s) c(s) ds for piecewise constant sigma and c. Cycles integrates the same
continuous L with an absorption coefficient (Volume Absorption, black colour: sigma_a = density)
and an emission coefficient (Emission: colour x strength per unit length). So the node tree is
  value -> Map Range [tf_vmin, tf_vmax] -> ColorRamp (a copy of the D2VR ramp) -> colour c, alpha a
  sigma = -ln(1 - a) / reference_mm / scene units per mm   (extinction per scene unit)
  shader = Volume Absorption(density = sigma) + Emission(colour = c, strength = sigma).
No scattering, so lights and the world do not matter.
"""
from __future__ import annotations

import bpy

from . import compat, rendering, transfer


def _copy_ramp(src, dst) -> None:
    dst.interpolation = src.interpolation
    dst.color_mode = src.color_mode
    dst.hue_interpolation = src.hue_interpolation
    els = dst.elements
    while len(els) > 1:
        els.remove(els[-1])
    first = src.elements[0]
    els[0].position, els[0].color = first.position, first.color
    for e in src.elements[1:]:
        n = els.new(e.position)
        n.color = e.color


def build(material, obj, scene_units_per_mm: float, grid_name: str = "density") -> None:
    """(Re)builds `material`'s node tree from D2VR object `obj`'s transfer function."""
    p = obj.d2vr
    tex = transfer.ensure_texture(obj)
    compat.enable_nodes(material)
    nt = material.node_tree
    nt.nodes.clear()
    n = nt.nodes
    out = n.new("ShaderNodeOutputMaterial")
    attr = n.new("ShaderNodeAttribute")
    attr.attribute_name = grid_name
    mr = n.new("ShaderNodeMapRange")
    mr.clamp = True
    mr.inputs["From Min"].default_value = p.tf_vmin
    mr.inputs["From Max"].default_value = p.tf_vmax
    ramp = n.new("ShaderNodeValToRGB")
    _copy_ramp(tex.color_ramp, ramp.color_ramp)
    one_minus = n.new("ShaderNodeMath")
    one_minus.operation = "SUBTRACT"
    one_minus.inputs[0].default_value = 1.0
    one_minus.use_clamp = False
    floor = n.new("ShaderNodeMath")  # keep 1 - a > 0 so ln stays finite (a = 1: fully opaque)
    floor.operation = "MAXIMUM"
    floor.inputs[1].default_value = 1e-12
    ln = n.new("ShaderNodeMath")
    ln.operation = "LOGARITHM"
    ln.inputs[1].default_value = 2.718281828459045
    scale = n.new("ShaderNodeMath")
    scale.operation = "MULTIPLY"
    ref = transfer.reference_step_mm(obj, rendering.pixel_mm(obj))
    scale.inputs[1].default_value = -1.0 / (ref * scene_units_per_mm)
    absorb = n.new("ShaderNodeVolumeAbsorption")
    absorb.inputs["Color"].default_value = (0.0, 0.0, 0.0, 1.0)
    emit = n.new("ShaderNodeEmission")
    add = n.new("ShaderNodeAddShader")
    links = nt.links
    links.new(attr.outputs["Fac"], mr.inputs["Value"])
    links.new(mr.outputs["Result"], ramp.inputs["Fac"])
    links.new(ramp.outputs["Alpha"], one_minus.inputs[1])
    links.new(one_minus.outputs[0], floor.inputs[0])
    links.new(floor.outputs[0], ln.inputs[0])
    links.new(ln.outputs[0], scale.inputs[0])
    links.new(scale.outputs[0], absorb.inputs["Density"])
    links.new(ramp.outputs["Color"], emit.inputs["Color"])
    links.new(scale.outputs[0], emit.inputs["Strength"])
    links.new(absorb.outputs[0], add.inputs[0])
    links.new(emit.outputs[0], add.inputs[1])
    links.new(add.outputs[0], out.inputs["Volume"])
    for k, node in enumerate((attr, mr, ramp, one_minus, floor, ln, scale, absorb, emit, add, out)):
        node.location = (220 * k - 1200, 0)


def material_for(vol_obj, obj, scene_units_per_mm: float):
    name = f"{obj.name} D2VR volume"
    mat = bpy.data.materials.get(name) or bpy.data.materials.new(name)
    build(mat, obj, scene_units_per_mm)
    vol = vol_obj.data
    if len(vol.materials) == 0:
        vol.materials.append(mat)
    else:
        vol.materials[0] = mat
    return mat
