# SPDX-License-Identifier: GPL-3.0-or-later
"""Operators of the D2VR add-on, registered in this order, and their menu entries."""
from __future__ import annotations

import bpy

from . import import_projections, render_image, vdb, volume_ops

classes = (
    import_projections.classes
    + volume_ops.classes
    + render_image.classes
    + vdb.classes
)


def register_extra() -> None:
    bpy.types.TOPBAR_MT_file_import.append(import_projections.menu_import)
    bpy.types.VIEW3D_MT_volume_add.append(import_projections.menu_add)


def unregister_extra() -> None:
    bpy.types.VIEW3D_MT_volume_add.remove(import_projections.menu_add)
    bpy.types.TOPBAR_MT_file_import.remove(import_projections.menu_import)
