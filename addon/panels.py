# SPDX-License-Identifier: GPL-3.0-or-later
"""The D2VR panel: View3D > Sidebar > D2VR, for the active D2VR object."""
from __future__ import annotations

import os

import bpy

from . import cache, jobs, source_info
from .operators.common import active_volume


def split(layout):
    """Blender's property-split layout: labels in a column on the left, no animation decorators."""
    layout.use_property_split = True
    layout.use_property_decorate = False
    return layout


def alert_lines(layout, text: str, icon: str = "ERROR", width: int = 40) -> None:
    """A message as wrapped alert labels (layout.label cuts a long line off)."""
    col = layout.column(align=True)
    col.alert = True
    for k, line in enumerate(source_info.wrap(text, width)):
        col.label(text=line, icon=icon if k == 0 else "BLANK1")


def source_problem(obj) -> str:
    """Why obj's source cannot be loaded ('' if it can, or is a phantom)."""
    p = obj.d2vr
    if p.source_kind != "FILE":
        return ""
    path = cache.source_path(obj)
    if not path:
        return "No source: set the file or folder below"
    if not os.path.exists(path):
        return f"Source not found at {path} (moved or deleted?): set where it is now below"
    return ""


def job_line(layout, obj) -> None:
    """The object's running jobs, one line each."""
    key = obj.d2vr.uid
    for kind in ("load", "render", "export", "compare"):
        job = jobs.running(kind, key) if key else None
        if job is not None:
            layout.label(text=f"{job.stage} {100 * job.progress:.0f} % ({job.seconds():.0f} s)", icon="SORTTIME")


def draw_preprocessing(layout, owner) -> None:
    """The pre-processing settings of the import operator or of an object (props.PREPROCESSING)."""
    split(layout)
    layout.prop(owner, "center_mode")
    if owner.center_mode == "MANUAL":
        layout.prop(owner, "center_px")
    layout.prop(owner, "rotation")
    layout.prop(owner, "use_crop")
    if owner.use_crop:
        layout.prop(owner, "crop_rows")
        layout.prop(owner, "crop_cols")
    layout.prop(owner, "bin")
    layout.prop(owner, "use_pixel_size")
    if owner.use_pixel_size:
        layout.prop(owner, "pixel_size_mm")


class _D2VRPanel:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "D2VR"

    @classmethod
    def poll(cls, context):
        return active_volume(context) is not None


class D2VR_PT_main(bpy.types.Panel):
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "D2VR"
    bl_label = "D2VR"

    def draw(self, context):
        layout = self.layout
        obj = active_volume(context)
        row = layout.row(align=True)
        row.operator("d2vr.import_projections", text="Import", icon="IMPORT")
        row.operator("d2vr.add_phantom", text="Phantom", icon="VOLUME_DATA")
        if obj is None:
            layout.label(text="Select a D2VR object (or import one).")
            return
        p = obj.d2vr
        problem = source_problem(obj)
        if problem:
            alert_lines(layout, problem + " (Source, below)")
        job_line(layout, obj)
        layout.prop(p, "mode", expand=True)
        col = split(layout.column())
        if p.mode == "ISO":
            col.prop(p, "iso_value", text="Iso (1/mm)")
            col.prop(p, "shade")
            col.prop(p, "surface_color", text="Colour")
        elif p.mode == "MIP":
            col.prop(p, "window")
        elif p.mode == "DRR":
            col.prop(p, "drr_window")
        row = layout.row(align=True)
        row.operator("d2vr.render_active", text="Render image", icon="RENDER_STILL")
        row.operator("d2vr.frame_camera", text="", icon="CAMERA_DATA")
        e = cache.peek(obj)
        if e is not None and "render" in e.stats:
            st = e.stats["render"]
            layout.label(text=f"Last render {st.get('total_seconds', 0):.2f} s, {st.get('samples', 0)} samples")


class D2VR_PT_source(_D2VRPanel, bpy.types.Panel):
    bl_label = "Source"
    bl_parent_id = "D2VR_PT_main"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout = self.layout
        obj = active_volume(context)
        p = obj.d2vr
        layout.prop(p, "source_kind", expand=True)
        if p.source_kind == "FILE":
            problem = source_problem(obj)
            if problem:
                alert_lines(layout, problem)
            layout.prop(p, "source", text="")
            for w in source_info.warnings(cache.source_path(obj), p.use_pixel_size):
                alert_lines(layout, w, icon="INFO")
            draw_preprocessing(layout.column(), p)
        else:
            col = split(layout.column())
            col.prop(p, "phantom")
            col.prop(p, "phantom_views")
            col.prop(p, "phantom_size")
            col.prop(p, "phantom_radius_mm")
            col.prop(p, "phantom_noise")
            col.prop(p, "phantom_margin")
        layout.operator("d2vr.reload", icon="FILE_REFRESH")
        if p.info:
            box = layout.box()
            for line in p.info.splitlines()[:8]:
                box.label(text=line)


class D2VR_PT_reconstruction(_D2VRPanel, bpy.types.Panel):
    bl_label = "Reconstruction"
    bl_parent_id = "D2VR_PT_main"

    def draw(self, context):
        layout = self.layout
        p = active_volume(context).d2vr
        col = split(layout.column())
        col.prop(p, "filter")
        col.prop(p, "cutoff")
        col.prop(p, "interpolation", text="Kernel")  # "Interpolation" is cut off at the default width
        col.prop(p, "gradient")
        col.prop(p, "step_mm")
        col.prop(p, "use_culling", text="Skip empty space")  # beside the box: not cut off
        sub = col.column()
        sub.active = p.use_culling
        sub.prop(p, "octree_depth", text="Octree")


class D2VR_PT_transfer(_D2VRPanel, bpy.types.Panel):
    bl_label = "Transfer function"
    bl_parent_id = "D2VR_PT_main"

    @classmethod
    def poll(cls, context):
        obj = active_volume(context)
        return obj is not None and obj.d2vr.mode == "DVR"

    def draw(self, context):
        layout = self.layout
        obj = active_volume(context)
        p = obj.d2vr
        row = layout.row(align=True)
        for key, label in (("BONE", "Bone"), ("SOFT_TISSUE", "Soft tissue"), ("CT_WINDOW", "CT window")):
            row.operator("d2vr.transfer_preset", text=label).preset = key
        if p.transfer is not None:
            layout.template_color_ramp(p.transfer, "color_ramp", expand=True)
        else:
            layout.label(text="No ramp yet: pick a preset.")
        col = split(layout.column())
        col.prop(p, "tf_vmin")
        col.prop(p, "tf_vmax")
        col.prop(p, "tf_reference_mm", text="Slab (mm)")
        col.operator("d2vr.auto_window", icon="AUTO")


class D2VR_PT_preview(_D2VRPanel, bpy.types.Panel):
    bl_label = "Viewport preview"
    bl_parent_id = "D2VR_PT_main"

    def draw_header(self, context):
        self.layout.prop(active_volume(context).d2vr, "show_preview", text="")

    def draw(self, context):
        layout = self.layout
        p = active_volume(context).d2vr
        layout.active = p.show_preview
        layout.prop(p, "preview_source", expand=True)
        split(layout)
        layout.prop(p, "preview_quality", text="Quality")
        col = layout.column()
        col.active = p.preview_quality == "CUSTOM"
        col.prop(p, "preview_slices")
        col.prop(p, "preview_resolution")
        layout.prop(p, "preview_orbit_views", text="Orbit views")
        if p.preview_source == "GRID":
            layout.prop(p, "preview_grid_size")
        from . import preview

        note = preview.status_text(active_volume(context))
        if note:
            col = layout.column(align=True)
            col.alert = note.startswith("Preview unavailable")
            for line in source_info.wrap(note, 40):
                col.label(text=line)


class D2VR_PT_grid(_D2VRPanel, bpy.types.Panel):
    bl_label = "Grid DVR (OpenVDB)"
    bl_parent_id = "D2VR_PT_main"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout = self.layout
        p = active_volume(context).d2vr
        split(layout)
        layout.prop(p, "vdb_resolution")
        layout.operator("d2vr.export_vdb", icon="EXPORT")
        layout.prop(context.scene.d2vr, "compare_samples")
        layout.prop(context.scene.d2vr, "render_max_px")
        layout.operator("d2vr.compare", icon="IMAGE_REFERENCE")
        if context.scene.d2vr.last_compare:
            box = layout.box()
            for part in context.scene.d2vr.last_compare.split("; "):
                box.label(text=part)


class RENDER_PT_d2vr(bpy.types.Panel):
    """Render Properties of the D2VR engine (as other engines add theirs): the sampling of the
    active D2VR object, the image size cap of Render image, the coarse first image and drafts."""

    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "render"
    bl_label = "D2VR"
    COMPAT_ENGINES = {"D2VR"}

    @classmethod
    def poll(cls, context):
        return context.engine in cls.COMPAT_ENGINES

    def draw(self, context):
        layout = split(self.layout)
        sd = context.scene.d2vr
        layout.prop(sd, "render_max_px")
        layout.prop(sd, "coarse_first")
        layout.prop(sd, "pixel_stride")
        sub = layout.column()
        sub.active = sd.pixel_stride > 1
        sub.prop(sd, "refine_threshold")
        obj = active_volume(context)
        if obj is None:
            layout.label(text="Select a D2VR object for its sampling settings")
            return
        p = obj.d2vr
        col = layout.column(heading=obj.name)
        col.prop(p, "step_mm")
        col.prop(p, "preview_quality")
        col.prop(p, "use_culling")
        sub = col.column()
        sub.active = p.use_culling
        sub.prop(p, "octree_depth")
        layout.label(text="Threads: all cores (the native renderer's thread pool)", icon="INFO")


classes = (D2VR_PT_main, D2VR_PT_source, D2VR_PT_reconstruction, D2VR_PT_transfer, D2VR_PT_preview, D2VR_PT_grid,
           RENDER_PT_d2vr)


# Where the panels are, for messages that send the user there: built from the registered
# bl_category and bl_labels (one place: a renamed panel renames the messages).
SIDEBAR = "3D Viewport > Sidebar (N)"
_BY_ID = {c.__name__: c for c in classes if c.bl_space_type == "VIEW_3D"}


def ui_path(cls) -> str:
    """The UI path of a D2VR panel, e.g. '3D Viewport > Sidebar (N) > D2VR tab > D2VR > Source'."""
    labels, c = [], cls
    while c is not None:
        labels.insert(0, c.bl_label)
        c = _BY_ID.get(getattr(c, "bl_parent_id", ""))
    return f"{SIDEBAR} > {cls.bl_category} tab > " + " > ".join(labels)


def source_location() -> str:
    """Where a D2VR object's source is set (its Source subpanel, with the object active)."""
    return ui_path(D2VR_PT_source)
