# SPDX-License-Identifier: GPL-3.0-or-later
"""Defaults of a fresh import: each mode's window in that mode's units, menus, units, messages."""
from __future__ import annotations

import numpy as np
import pytest

import bpy

from conftest import add_phantom, set_resolution

# A default render may saturate (value >= the window's top) this fraction of the covered pixels.
MAX_SATURATED = 0.05


@pytest.mark.parametrize("phantom", ["MARSCHNER_LOBB", "SHEPP_LOGAN"])
@pytest.mark.parametrize("mode", ["MIP", "DRR"])
def test_default_window_does_not_saturate(scene, mode, phantom):
    from d2vr_blender import camera, rendering

    obj = add_phantom(views=24, size=24, radius_mm=10.0, phantom=phantom, mode=mode)
    set_resolution(scene, 40, 32)
    bpy.ops.d2vr.frame_camera()
    rgba, _ = rendering.render_object(obj, camera.from_blender(scene.camera, scene, obj))
    covered = rgba[..., 3] > 0
    assert covered.sum() > 100
    value = rgba[..., 0][covered]  # rgb = (v - lo) / (hi - lo), unclamped
    saturated = float(np.mean(value >= 1.0))
    assert saturated <= MAX_SATURATED, (mode, phantom, saturated, tuple(obj.d2vr.window), tuple(obj.d2vr.drr_window))
    assert value.max() > 0.5  # and not dark: the window is near the image's range



def test_window_from_data_resets_the_modes_own_window(scene):
    from d2vr_blender import objects

    obj = add_phantom(views=16, size=16, radius_mm=10.0, mode="DRR")
    p = obj.d2vr
    want_drr, want_mip = tuple(p.drr_window), tuple(p.window)
    assert want_drr[1] > 2.0 * want_mip[1]  # line integrals over ~20 mm, not field values
    p.drr_window = p.window = (0.0, 0.1)
    assert bpy.ops.d2vr.auto_window() == {"FINISHED"}
    assert tuple(p.drr_window) == pytest.approx(want_drr) and tuple(p.window) == (0.0, pytest.approx(0.1))
    p.mode = "MIP"
    assert bpy.ops.d2vr.auto_window() == {"FINISHED"}
    assert tuple(p.window) == pytest.approx(objects.mip_window(obj))

def _d2vr_entries(menu) -> list:
    return [f for f in menu._dyn_ui_initialize() if "d2vr" in getattr(f, "__module__", "")]


def test_phantom_is_under_add_volume_not_the_top_of_add():
    from d2vr_blender.operators import import_projections

    assert _d2vr_entries(bpy.types.VIEW3D_MT_volume_add) == [import_projections.menu_add]
    assert _d2vr_entries(bpy.types.VIEW3D_MT_add) == []


def test_exported_volume_is_light_in_the_viewport_and_rendered(scene, tmp_path):
    from d2vr_blender.operators import vdb

    add_phantom(views=16, size=16, radius_mm=1.0)
    obj = bpy.context.view_layer.objects.active
    assert bpy.ops.d2vr.export_vdb(filepath=str(tmp_path / "g.vdb"), resolution=8) == {"FINISHED"}
    vol_obj = obj.d2vr.vdb_object
    assert vol_obj.display_type == "BOUNDS"
    assert vol_obj.data.display.density == pytest.approx(vdb.VIEWPORT_DENSITY)
    assert not vol_obj.hide_render and not vol_obj.hide_viewport and vol_obj.visible_get()


def _units(scene) -> dict:
    us = scene.unit_settings
    return {k: getattr(us, k) for k in ("system", "scale_length", "length_unit", "mass_unit", "time_unit")}


def test_import_with_defaults_leaves_the_scene_units_unchanged(scene):
    before = _units(scene)
    obj = add_phantom(views=8, size=8, radius_mm=10.0, margin=1.0)
    assert _units(scene) == before
    assert obj.scale[0] == pytest.approx(0.001 / scene.unit_settings.scale_length)  # true size in the scene's units
    for op in (bpy.ops.d2vr.add_phantom, bpy.ops.d2vr.import_projections):
        assert op.get_rna_type().properties["set_scene_units"].default is False


def _panel_chain_ok(path: str) -> bool:
    """'3D Viewport > Sidebar (N) > <category> tab[ > <label> > <label>...]' names registered panels."""
    from d2vr_blender import panels

    head, _, rest = path.partition(panels.SIDEBAR + " > ")
    assert not head and rest, path
    tab, *labels = rest.split(" > ")
    assert tab.endswith(" tab"), path
    category = tab[: -len(" tab")]
    if not any(getattr(c, "bl_category", None) == category for c in bpy.types.Panel.__subclasses__()):
        return False
    parent = ""
    for label in labels:
        found = [c for c in bpy.types.Panel.__subclasses__()
                 if getattr(c, "bl_category", None) == category and c.bl_label == label
                 and getattr(c, "bl_parent_id", "") == parent and getattr(c, "bl_space_type", "") == "VIEW_3D"
                 and getattr(c, "bl_region_type", "") == "UI"]
        if len(found) != 1:
            return False
        parent = found[0].__name__
    return True


def test_messages_name_registered_panels_and_no_missing_docs(scene):
    import os
    import re

    import d2vr_blender
    from d2vr_blender import cache, panels

    obj = add_phantom(views=8, size=8, radius_mm=1.0)
    obj.d2vr.source_kind, obj.d2vr.source = "FILE", ""
    cache.clear(obj)
    messages = []
    for source in ("", "/nonexistent/d2vr/set"):
        obj.d2vr.source = source
        with pytest.raises(cache.SourceMissing) as e:
            cache.field(obj)
        messages.append(str(e.value))
    # Blender 4.2+ deletes an extension's bl_info (its manifest, which has no location, replaces it).
    bl_info = getattr(d2vr_blender, "bl_info", None)
    if bl_info is not None:
        messages.append(bl_info["location"].split("; ")[1])
    for m in messages:
        paths = re.findall(re.escape(panels.SIDEBAR) + r"(?: > [^;,()']+?)+(?= \(|$|;|,|\)|')", m)
        assert paths, m
        for path in paths:
            assert _panel_chain_ok(path.strip()), (path, m)
    # No message of the add-on's own sources names a place that does not exist: the old
    # "Object > D2VR" (there is no such menu or tab) or a docs/ file (the zip has no docs).
    root = os.path.dirname(d2vr_blender.__file__)
    for dirpath, dirs, files in os.walk(root):
        dirs[:] = [d for d in dirs if d not in ("d2vr", "__pycache__")]  # d2vr/: the bundled package
        for name in files:
            if name.endswith(".py"):
                text = open(os.path.join(dirpath, name), encoding="utf-8").read()
                assert "Object > D2VR" not in text and "docs/" not in text, name
    assert bl_info is None or "doc_url" not in bl_info or bl_info["doc_url"].startswith("http")
