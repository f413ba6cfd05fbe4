# SPDX-License-Identifier: GPL-3.0-or-later
"""Fixtures of the Blender tests: a fresh empty scene per test, the shared data folder, and
helpers to make small D2VR objects quickly."""
from __future__ import annotations

import os

import pytest

import bpy

from addon_module import ADDON, is_bpy_module, refresh_alias

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
SHARED_DATA = os.environ.get("D2VR_SHARED_DATA") or os.path.normpath(os.path.join(ROOT, "..", "shared", "data"))

# A stand-alone script of the I/O tests (run with its own arguments by ctest), not a pytest module.
collect_ignore = ["test_vdb_import.py"]


def pytest_configure(config):
    config.addinivalue_line("markers", "gpu: needs a GPU context (run under xvfb-run, not -b)")
    config.addinivalue_line("markers", "blender_binary: starts a Blender executable (not in Blender as a module)")
    config.addinivalue_line("markers", "window: needs a Blender window (GUI mode under xvfb-run)")


def pytest_collection_modifyitems(config, items):
    if is_bpy_module():  # pip's bpy has no executable: its command line cannot be tested
        skip = pytest.mark.skip(reason="Blender as a Python module has no Blender executable")
        for item in items:
            if "blender_binary" in item.keywords:
                item.add_marker(skip)
    if bpy.app.background:  # bpy lists a window there too, but nothing can draw it (redraw_timer's poll fails)
        skip = pytest.mark.skip(reason="no Blender window to draw in background mode")
        for item in items:
            if "window" in item.keywords:
                item.add_marker(skip)


def free_gpu() -> None:
    """Frees the preview's GPU objects (Blender may crash at exit if scripts still hold them)."""
    import sys

    mod = sys.modules.get(f"{ADDON}.preview.draw")
    if mod is not None and hasattr(mod, "free_all"):
        mod.free_all()


@pytest.fixture(autouse=True)
def scene():
    """An empty scene (and an empty D2VR cache) for every test."""
    bpy.ops.wm.read_homefile(use_empty=True)
    refresh_alias()
    from d2vr_blender import cache

    cache.clear()
    yield bpy.context.scene
    free_gpu()


@pytest.fixture
def shared_data():
    if not os.path.isdir(SHARED_DATA):
        pytest.skip(f"shared data folder {SHARED_DATA} is absent")
    return SHARED_DATA


@pytest.fixture
def d2vr():
    import d2vr as module

    return module


def add_phantom(views: int = 24, size: int = 24, radius_mm: float = 10.0, phantom: str = "MARSCHNER_LOBB",
                mode: str = "DVR", margin: float = 1.1, **options):
    """A small scanned phantom as a D2VR object (the active object); options: more operator options."""
    r = bpy.ops.d2vr.add_phantom(phantom=phantom, views=views, size=size, radius_mm=radius_mm, mode=mode,
                                 margin=margin, **options)
    assert r == {"FINISHED"}
    return bpy.context.view_layer.objects.active


def set_resolution(scene, w: int, h: int) -> None:
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = w, h, 100


def render_to_array(scene, path: str):
    """F12 of the scene into an EXR (float, linear, premultiplied) and back as (H, W, 4) top-down."""
    import d2vr

    r = scene.render
    r.image_settings.file_format = "OPEN_EXR"
    r.image_settings.color_mode = "RGBA"
    r.image_settings.color_depth = "32"
    r.filepath = path
    bpy.ops.render.render(write_still=True)
    return d2vr.read_image(path)
