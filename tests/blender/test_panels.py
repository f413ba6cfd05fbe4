# SPDX-License-Identifier: GPL-3.0-or-later
"""Panels draw (against a recording layout: background mode never draws the UI), the property
names they use exist, and the small operators of the panel work."""
from __future__ import annotations

import bpy
import pytest

from conftest import add_phantom


class Recorder:
    """A stand-in for UILayout: records prop() calls and checks the properties exist."""

    def __init__(self, log):
        self._log = log
        self.active = True
        self.alert = False
        self.enabled = True

    def __setattr__(self, name, value):
        if name in ("use_property_split", "use_property_decorate"):
            self._log.append((name, value))
        object.__setattr__(self, name, value)

    def prop(self, data, name, **kw):
        assert hasattr(data, name) or name in data.bl_rna.properties, f"{type(data).__name__} has no {name}"
        self._log.append(("prop", name))

    def operator(self, idname, **kw):
        cat, name = idname.split(".")
        assert hasattr(getattr(bpy.ops, cat), name), idname
        self._log.append(("operator", idname))
        return type("OperatorProps", (), {})()

    def label(self, **kw):
        self._log.append(("label", kw.get("text", "")))

    def template_color_ramp(self, data, name, **kw):
        assert getattr(data, name) is not None
        self._log.append(("ramp", name))

    def _sub(self, *a, **kw):
        return Recorder(self._log)

    row = column = box = split = _sub


def draw(panel_cls, context, log):
    panel = type("Stub", (), {"layout": Recorder(log)})()
    if hasattr(panel_cls, "draw_header"):
        panel_cls.draw_header(panel, context)
    panel_cls.draw(panel, context)


@pytest.mark.parametrize("mode", ["ISO", "DVR", "MIP", "DRR"])
def test_panels_draw_for_every_mode(scene, mode):
    from d2vr_blender import panels

    obj = add_phantom(views=8, size=8, mode=mode)
    ctx = bpy.context
    log = []
    for cls in panels.classes:
        if cls.poll(ctx) if hasattr(cls, "poll") else True:
            draw(cls, ctx, log)
    names = {n for k, n in log if k == "prop"}
    assert "mode" in names and "filter" in names and "show_preview" in names
    assert ("ramp", "color_ramp") in log if mode == "DVR" else ("ramp", "color_ramp") not in log
    obj.d2vr.source_kind = "FILE"
    obj.d2vr.preview_source = "GRID"
    draw(panels.D2VR_PT_source, ctx, log)
    draw(panels.D2VR_PT_preview, ctx, log)


def test_main_panel_without_a_volume(scene):
    from d2vr_blender import panels

    log = []
    draw(panels.D2VR_PT_main, bpy.context, log)
    assert ("operator", "d2vr.import_projections") in log


def test_presets_and_auto_window(scene):
    obj = add_phantom(views=16, size=16, mode="DVR")
    assert bpy.ops.d2vr.transfer_preset(preset="BONE") == {"FINISHED"}
    ramp = obj.d2vr.transfer.color_ramp
    assert len(ramp.elements) == 4 and ramp.elements[0].color[3] == 0.0
    obj.d2vr.tf_vmin, obj.d2vr.tf_vmax = -5.0, 5.0
    assert bpy.ops.d2vr.auto_window() == {"FINISHED"}
    assert -1.0 < obj.d2vr.tf_vmin < obj.d2vr.tf_vmax < 2.0


def test_transfer_function_follows_the_ramp(scene, d2vr):
    obj = add_phantom(views=8, size=8, mode="DVR")
    from d2vr_blender import rendering, transfer

    p = obj.d2vr
    p.tf_vmin, p.tf_vmax, p.tf_reference_mm = 0.0, 1.0, 0.5
    ramp = p.transfer.color_ramp
    transfer.apply_preset(p.transfer, "CT_WINDOW")  # alpha 0 -> 0.5 linearly
    tf = transfer.transfer_function(obj, rendering.pixel_mm(obj))
    sigma = tf.lookup([0.0, 0.5, 1.0])[:, 3]
    # opacity 0.5 per 0.5 mm at the top: sigma = -ln(1 - 0.5) / 0.5
    assert sigma[0] == pytest.approx(0.0, abs=1e-6)
    assert sigma[2] == pytest.approx(-2.0 * __import__("math").log(0.5), rel=1e-4)
    sig_before = transfer.ramp_signature(obj)
    ramp.elements[1].color = (1.0, 0.0, 0.0, 1.0)
    assert transfer.ramp_signature(obj) != sig_before
    p.tf_vmin = p.tf_vmax
    with pytest.raises(ValueError, match="From"):
        transfer.transfer_function(obj, 1.0)


def test_import_dialog_draws_the_same_preprocessing_as_the_panel(scene):
    """The import operator and the object panel share draw_preprocessing; every pre-processing
    name exists on both (the import copies them by name onto Object.d2vr)."""
    from d2vr_blender import panels, props
    from d2vr_blender.operators.import_projections import D2VR_OT_import_projections as Op

    annotations = {}
    for cls in reversed(Op.__mro__):
        annotations.update(getattr(cls, "__annotations__", {}))
    obj = add_phantom(views=8, size=8)
    for name in props.PREPROCESSING:
        assert name in annotations, name
        assert name in obj.d2vr.bl_rna.properties, name
    # Draw the dialog on a stand-in that has the pre-processing values set as a user might.
    values = {n: getattr(obj.d2vr, n) for n in props.PREPROCESSING}
    values.update(center_mode="MANUAL", use_crop=True, use_pixel_size=True)
    log = []
    stub = type("Stub", (), {"layout": Recorder(log), **values,
                             **{k: None for k in annotations if k not in values}})()
    Op.draw(stub, bpy.context)
    drawn = [n for k, n in log if k == "prop"]
    assert set(props.PREPROCESSING) <= set(drawn), set(props.PREPROCESSING) - set(drawn)
    log.clear()
    panels.draw_preprocessing(Recorder(log), obj.d2vr)  # defaults: no centre column, no crop fields
    assert [n for k, n in log if k == "prop"] == ["center_mode", "rotation", "use_crop", "bin", "use_pixel_size"]


def test_volume_operators_need_an_active_volume(scene):
    """OnActiveVolume.poll: the operators on the active D2VR object are unavailable without one."""
    ops = [bpy.ops.d2vr.export_vdb, bpy.ops.d2vr.compare, bpy.ops.d2vr.transfer_preset, bpy.ops.d2vr.auto_window,
           bpy.ops.d2vr.frame_camera, bpy.ops.d2vr.render_active, bpy.ops.d2vr.reload]
    assert not any(op.poll() for op in ops)
    add_phantom(views=8, size=8)
    assert all(op.poll() for op in ops)


def test_every_panel_uses_property_split_without_decorators(scene):
    """Blender's layout for settings: labels in their own column (not cut off at the default sidebar
    width) and no animation dots, in every D2VR panel that draws properties."""
    from d2vr_blender import panels

    add_phantom(views=8, size=8, mode="DVR")
    ctx = bpy.context
    for cls in panels.classes:
        if cls is panels.RENDER_PT_d2vr:
            continue  # (its poll asks for the D2VR engine; drawn below)
        if hasattr(cls, "poll") and not cls.poll(ctx):
            continue
        log = []
        draw(cls, ctx, log)
        if any(k == "prop" for k, _ in log):
            assert ("use_property_split", True) in log, cls.__name__
            assert ("use_property_decorate", False) in log, cls.__name__
    log = []
    draw(panels.RENDER_PT_d2vr, ctx, log)
    assert ("use_property_split", True) in log
    assert {"step_mm", "preview_quality", "use_culling", "octree_depth", "render_max_px"} <= {n for k, n in log if k == "prop"}


def test_render_properties_has_the_engines_panel(scene):
    from d2vr_blender import panels

    cls = panels.RENDER_PT_d2vr
    assert cls.bl_space_type == "PROPERTIES" and cls.bl_context == "render" and cls.COMPAT_ENGINES == {"D2VR"}
    assert hasattr(bpy.types, "RENDER_PT_d2vr")
    scene.render.engine = "BLENDER_WORKBENCH"  # in every Blender (EEVEE is BLENDER_EEVEE_NEXT in 4.2-4.5)
    assert not cls.poll(bpy.context)
    scene.render.engine = "D2VR"
    assert cls.poll(bpy.context)


def test_every_setting_has_a_tooltip_and_attenuations_show_enough_digits(scene):
    from d2vr_blender import props

    for cls in (props.D2VR_PG_object, props.D2VR_PG_scene):
        for prop in cls.bl_rna.properties:
            if prop.identifier in ("rna_type", "name") or prop.is_hidden:
                continue
            assert prop.description.strip(), f"{cls.__name__}.{prop.identifier} has no tooltip"
    rna = props.D2VR_PG_object.bl_rna.properties
    # Attenuations are ~1e-3 per mm on real scans (tooth.h5: threshold 0.0033): 6 decimals show 4
    # significant digits of them; the label says the unit.
    for name in ("tf_vmin", "tf_vmax", "iso_value", "window"):
        assert rna[name].precision >= 6 and "1/mm" in rna[name].name, name
