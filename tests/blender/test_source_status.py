# SPDX-License-Identifier: GPL-3.0-or-later
"""What a user is told about a source: a moved one right when the file opens (load_post: a
WARNING naming the Source panel, and an alert in the panels), and a missing pixel size (1 mm
assumed) in the import dialog, the import's report and the Source panel."""
from __future__ import annotations

import json
import os


import bpy

from test_panels import Recorder, draw


def _saved_set(d2vr, folder, pixel_size: bool = True) -> str:
    s = d2vr.scan(d2vr.MarschnerLobb(6.0, 0.25, 4.0), d2vr.uniform_geometry(8, 8, 8, 4.0, -4.0, 4.0), 8, 8)
    manifest = d2vr.save_projection_set(s, str(folder))
    if not pixel_size:
        m = json.load(open(manifest))
        del m["detector"]["pixel_size_mm"]
        json.dump(m, open(manifest, "w"))
    return manifest


def test_a_moved_source_is_reported_when_the_file_opens(scene, tmp_path, d2vr):
    from d2vr_blender import panels, preview

    folder = tmp_path / "scan"
    _saved_set(d2vr, folder)
    assert bpy.ops.d2vr.import_projections(filepath=str(folder)) == {"FINISHED"}
    name = bpy.context.view_layer.objects.active.name
    blend = str(tmp_path / "scene.blend")
    bpy.ops.wm.save_as_mainfile(filepath=blend)
    bpy.ops.wm.open_mainfile(filepath=blend)
    assert preview.load_problems == []
    os.rename(folder, tmp_path / "moved")
    bpy.ops.wm.open_mainfile(filepath=blend)
    assert len(preview.load_problems) == 1
    msg = preview.load_problems[0]
    assert name in msg and "not found" in msg and panels.source_location() in msg, msg
    # ... and the panels say it in full (wrapped alert lines, not a cut-off status line).
    obj = bpy.data.objects[name]
    bpy.context.view_layer.objects.active = obj
    for cls in (panels.D2VR_PT_main, panels.D2VR_PT_source):
        log = []
        draw(cls, bpy.context, log)
        text = " ".join(t for k, t in log if k == "label")
        assert "Source not found" in text and "moved" in text, (cls.__name__, text)


def test_a_missing_pixel_size_is_reported_in_the_dialog_the_report_and_the_panel(scene, tmp_path, d2vr, capsys):
    from d2vr_blender import panels, source_info
    from d2vr_blender.operators.import_projections import D2VR_OT_import_projections as Op

    with_size = _saved_set(d2vr, tmp_path / "with")
    without = _saved_set(d2vr, tmp_path / "without", pixel_size=False)
    assert source_info.pixel_size_given(with_size) and source_info.pixel_size_given(str(tmp_path / "with"))
    assert source_info.pixel_size_given(without) is False
    assert source_info.warnings(without, pixel_size_overridden=True) == []
    (w,) = source_info.warnings(without, pixel_size_overridden=False)
    assert "1 mm is assumed" in w and "Override pixel size" in w
    # The dialog (drawn with the file chosen), before anything is loaded:
    annotations = {}
    for cls in reversed(Op.__mro__):
        annotations.update(getattr(cls, "__annotations__", {}))
    log = []
    stub = type("Stub", (), {**{k: None for k in annotations}, "layout": Recorder(log), "filepath": without,
                             "use_pixel_size": False, "center_mode": "FILE", "use_crop": False})()
    Op.draw(stub, bpy.context)
    assert "1 mm is assumed" in " ".join(t for k, t in log if k == "label")
    # The import's report, and the Source panel:
    assert bpy.ops.d2vr.import_projections(filepath=without) == {"FINISHED"}
    assert "1 mm is assumed" in capsys.readouterr().out
    log = []
    draw(panels.D2VR_PT_source, bpy.context, log)
    assert "1 mm is assumed" in " ".join(t for k, t in log if k == "label")


def test_hdf5_and_savu_sources_have_no_pixel_size(shared_data):
    from d2vr_blender import source_info

    assert source_info.pixel_size_given(os.path.join(shared_data, "tooth.h5")) is False
    assert source_info.pixel_size_given(os.path.join(shared_data, "savu_image_test")) is False
    assert source_info.pixel_size_given(os.path.join(shared_data, "nothing here")) is None
