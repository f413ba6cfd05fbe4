# SPDX-License-Identifier: GPL-3.0-or-later
"""File > Import > CT projection set (D2VR), Add > Volume > D2VR phantom, and Reload."""
from __future__ import annotations

import os

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, FloatVectorProperty, IntProperty, IntVectorProperty, StringProperty
from bpy_extras.io_utils import ImportHelper

from .. import cache, objects, props
from .common import OnActiveVolume, active_volume, reports_user_errors


class _VolumeOptions:
    """Options every way of making a D2VR object shares (copied onto Object.d2vr)."""

    filter: EnumProperty(name="Filter", items=props.FILTERS, default="RAM_LAK")
    cutoff: FloatProperty(name="Cut-off", default=1.0, min=0.01, max=1.0)
    interpolation: EnumProperty(name="Interpolation", items=props.INTERPOLATIONS, default="LINEAR")
    mode: EnumProperty(name="Mode", items=props.MODES, default="DVR")
    set_scene_units: BoolProperty(name="Scene in millimetres", default=False,
                                  description="Change the scene's units so that one scene unit is one millimetre "
                                              "(lengths shown in mm). Off: the scene's units are left as they are "
                                              "and the object is scaled to its true size in them")
    frame_camera: BoolProperty(name="Frame with camera", default=False,
                               description="Add (or move) the scene camera to frame the box")

    def cleanup(self, context):
        """After an error (reports_user_errors): remove the half-made object (self._obj)."""
        obj = getattr(self, "_obj", None)
        if obj is not None:
            objects.remove_object(obj)
            self._obj = None

    def copy_volume_options(self, obj) -> None:
        p = obj.d2vr
        p.filter, p.cutoff, p.interpolation = self.filter, self.cutoff, self.interpolation

    def finish(self, context, obj) -> None:
        objects.finish_import(context, obj, self.mode)
        layer = context.view_layer
        for o in layer.objects:  # (context.selected_objects is missing in timer contexts)
            o.select_set(False)
        obj.select_set(True)
        layer.objects.active = obj
        if self.frame_camera:
            from .. import camera
            camera.frame_object(context.scene, obj, context.scene.camera)


class D2VR_OT_import_projections(bpy.types.Operator, ImportHelper, _VolumeOptions):
    """Import a CT projection set (manifest, folder with manifest.json or Savu's layout, or HDF5 Data Exchange file)"""

    bl_idname = "d2vr.import_projections"
    bl_label = "Import CT projection set"
    bl_options = {"REGISTER", "UNDO"}

    filename_ext = ""
    filter_glob: StringProperty(default="*.json;*.h5;*.hdf5;*.hdf;*.nxs", options={"HIDDEN"})

    center_mode: EnumProperty(name="Centre of rotation", items=props.CENTER_MODES, default="FILE")
    center_px: FloatProperty(name="Centre column", default=0.0)
    rotation: EnumProperty(name="Rotation", items=props.ROTATIONS, default="FILE")
    use_crop: BoolProperty(name="Crop", default=False)
    crop_rows: IntVectorProperty(name="Rows", size=2, default=(0, 0), min=0)
    crop_cols: IntVectorProperty(name="Columns", size=2, default=(0, 0), min=0)
    bin: IntProperty(name="Bin", default=1, min=1, max=16)
    use_pixel_size: BoolProperty(name="Override pixel size", default=False)
    pixel_size_mm: FloatVectorProperty(name="Pixel size (mm)", size=2, default=(1.0, 1.0), min=1e-9, precision=5)
    relative_path: BoolProperty(name="Relative path", default=False,
                                description="Store the source relative to the .blend file")

    def draw(self, context):
        layout = self.layout
        box = layout.box()
        box.label(text="Pre-processing")
        from ..panels import draw_preprocessing  # panels imports the operators' package

        draw_preprocessing(box, self)
        box = layout.box()
        box.label(text="Reconstruction")
        box.prop(self, "filter")
        box.prop(self, "cutoff")
        box.prop(self, "interpolation")
        box.prop(self, "mode")
        layout.prop(self, "set_scene_units")
        layout.prop(self, "frame_camera")
        layout.prop(self, "relative_path")

    @reports_user_errors
    def execute(self, context):
        path = self.filepath
        if not path:
            self.report({"ERROR"}, "D2VR import: no file or folder given")
            return {"CANCELLED"}
        # Resolved once, to an absolute path ("//" against the .blend, else the current folder);
        # d2vr.load_projection_set takes it from there (layout detection included).
        path = os.path.abspath(bpy.path.abspath(path))
        if not os.path.exists(path):
            self.report({"ERROR"}, f"D2VR import: '{path}' does not exist")
            return {"CANCELLED"}
        if self.set_scene_units:
            objects.set_scene_millimetres(context.scene)
        name = os.path.basename(path.rstrip(os.sep)) or "projections"
        if name.lower() == "manifest.json":
            name = os.path.basename(os.path.dirname(path)) or name
        self._obj = obj = objects.new_volume_object(context, os.path.splitext(name)[0])
        p = obj.d2vr
        p.source_kind = "FILE"
        p.source = bpy.path.relpath(path) if self.relative_path and bpy.data.filepath else path
        for name in props.PREPROCESSING:
            setattr(p, name, getattr(self, name))
        self.copy_volume_options(obj)
        cache.field(obj)  # load + filter now, so errors are reported here
        self.finish(context, obj)
        self._obj = None
        report = cache.entry(obj).report or {}
        self.report({"INFO"}, f"D2VR: imported {obj.name}: {report.get('summary', '')}".strip())
        return {"FINISHED"}


class D2VR_OT_add_phantom(bpy.types.Operator, _VolumeOptions):
    """Add a D2VR object from a virtual scan of an analytic phantom"""

    bl_idname = "d2vr.add_phantom"
    bl_label = "D2VR phantom"
    bl_options = {"REGISTER", "UNDO"}

    phantom: EnumProperty(name="Phantom", items=props.PHANTOMS, default="MARSCHNER_LOBB")
    views: IntProperty(name="Views", default=64, min=2, max=4096)
    size: IntProperty(name="Detector size", default=64, min=8, max=4096)
    radius_mm: FloatProperty(name="Radius (mm)", default=10.0, min=1e-3)
    noise: FloatProperty(name="Photons", default=0.0, min=0.0, description="Poisson noise (0: none)")
    margin: FloatProperty(name="Margin", default=1.1, min=1.0, max=4.0,
                          description="Detector half-width (and half-height) in units of the radius")

    @reports_user_errors
    def execute(self, context):
        if self.set_scene_units:
            objects.set_scene_millimetres(context.scene)
        name = "Marschner-Lobb" if self.phantom == "MARSCHNER_LOBB" else "Shepp-Logan"
        self._obj = obj = objects.new_volume_object(context, name)
        p = obj.d2vr
        p.source_kind = "PHANTOM"
        p.phantom, p.phantom_views, p.phantom_size = self.phantom, self.views, self.size
        p.phantom_radius_mm, p.phantom_noise, p.phantom_margin = self.radius_mm, self.noise, self.margin
        self.copy_volume_options(obj)
        cache.field(obj)
        self.finish(context, obj)
        self._obj = None
        return {"FINISHED"}


class D2VR_OT_reload(OnActiveVolume, bpy.types.Operator):
    """Forget the cached projections of the active D2VR object and load them again from its source"""

    bl_idname = "d2vr.reload"
    bl_label = "Reload projections"
    bl_options = {"REGISTER"}

    @reports_user_errors
    def execute(self, context):
        obj = active_volume(context)
        cache.clear(obj)
        cache.field(obj)
        objects.sync_box(obj)
        obj.d2vr.info = str((cache.entry(obj).report or {}).get("summary", ""))[:1000]
        return {"FINISHED"}


def menu_import(self, context):
    self.layout.operator(D2VR_OT_import_projections.bl_idname, text="CT projection set (D2VR)")


def menu_add(self, context):
    self.layout.operator(D2VR_OT_add_phantom.bl_idname, text="D2VR phantom", icon="VOLUME_DATA")


classes = (D2VR_OT_import_projections, D2VR_OT_add_phantom, D2VR_OT_reload)
