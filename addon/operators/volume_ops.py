# SPDX-License-Identifier: GPL-3.0-or-later
"""Small operators on the active D2VR object: transfer-function presets, value window, camera."""
from __future__ import annotations

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, StringProperty

from .. import camera, objects, props, transfer
from .common import OnActiveVolume, active_volume, reports_user_errors


class D2VR_OT_transfer_preset(OnActiveVolume, bpy.types.Operator):
    """Replace the transfer function's ramp by a preset (over the current From..To window)"""

    bl_idname = "d2vr.transfer_preset"
    bl_label = "Transfer function preset"
    bl_options = {"REGISTER", "UNDO"}

    preset: EnumProperty(name="Preset", items=transfer.PRESET_ITEMS, default="CT_WINDOW")

    def execute(self, context):
        obj = active_volume(context)
        transfer.apply_preset(transfer.ensure_texture(obj), self.preset)
        obj.d2vr.tf_vmin = obj.d2vr.tf_vmin  # touch: redraw
        return {"FINISHED"}


class D2VR_OT_auto_window(OnActiveVolume, bpy.types.Operator):
    """Set the transfer function's From..To (and, in MIP or DRR, that mode's window) from the data's value range"""

    bl_idname = "d2vr.auto_window"
    bl_label = "Window from data"
    bl_options = {"REGISTER", "UNDO"}

    @reports_user_errors
    def execute(self, context):
        obj = active_volume(context)
        lo, hi = objects.auto_window(obj)
        p = obj.d2vr
        p.tf_vmin, p.tf_vmax = lo, hi
        if p.mode == "MIP":
            p.window = objects.mip_window(obj)
        elif p.mode == "DRR":
            p.drr_window = objects.drr_window(obj)
        msg = f"D2VR: From..To {lo:.4g} .. {hi:.4g}"
        if p.mode in ("MIP", "DRR"):
            w = props.mode_window(p)
            msg += f", {p.mode} window {w[0]:.4g} .. {w[1]:.4g}"
        self.report({"INFO"}, msg)
        return {"FINISHED"}


class D2VR_OT_frame_camera(OnActiveVolume, bpy.types.Operator):
    """Point the scene camera (made if there is none) at the active D2VR object's box"""

    bl_idname = "d2vr.frame_camera"
    bl_label = "Frame with camera"
    bl_options = {"REGISTER", "UNDO"}

    azimuth_deg: FloatProperty(name="Azimuth", default=35.0)
    elevation_deg: FloatProperty(name="Elevation", default=25.0)
    ortho: BoolProperty(name="Orthographic", default=False)

    @reports_user_errors
    def execute(self, context):
        obj = active_volume(context)
        camera.frame_object(context.scene, obj, context.scene.camera, self.azimuth_deg, self.elevation_deg,
                            self.ortho)
        return {"FINISHED"}


class D2VR_OT_report(bpy.types.Operator):
    """Show a D2VR message in the status bar and the Info log (used after loading a file)"""

    bl_idname = "d2vr.report"
    bl_label = "D2VR message"
    bl_options = {"INTERNAL"}

    message: StringProperty(name="Message", default="")
    level: EnumProperty(name="Level", items=[("WARNING", "Warning", ""), ("INFO", "Info", ""), ("ERROR", "Error", "")],
                        default="WARNING")

    def execute(self, context):
        self.report({self.level}, self.message)
        return {"FINISHED"}


classes = (D2VR_OT_transfer_preset, D2VR_OT_auto_window, D2VR_OT_frame_camera, D2VR_OT_report)
