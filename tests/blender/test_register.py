# SPDX-License-Identifier: GPL-3.0-or-later
"""Registering the add-on: twice on and off leaves nothing behind; without the native module
only the preferences register, and Blender still starts."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys

import addon_utils
import bpy
import pytest

from addon_module import ADDON, is_bpy_module


def footprint() -> dict:
    """Everything the add-on may add to Blender, as comparable values."""
    handlers = {name: sorted(getattr(f, "__module__", "") for f in getattr(bpy.app.handlers, name)
                             if "d2vr" in getattr(f, "__module__", ""))
                for name in ("load_pre", "load_post", "depsgraph_update_post", "save_pre")}
    return {
        "types": sorted(n for n in dir(bpy.types) if "D2VR" in n),
        "object_prop": hasattr(bpy.types.Object, "d2vr"),
        "scene_prop": hasattr(bpy.types.Scene, "d2vr"),
        "handlers": handlers,
        "import_menu": sum("d2vr" in getattr(f, "__module__", "") for f in bpy.types.TOPBAR_MT_file_import._dyn_ui_initialize()),
        "engines": sorted(e.bl_idname for e in bpy.types.RenderEngine.__subclasses__()
                          if "D2VR" in getattr(e, "bl_idname", "")),  # 4.x: HydraRenderEngine has none
    }


def test_register_unregister_twice_leaves_nothing_behind():
    on = footprint()
    assert on["object_prop"] and on["scene_prop"]
    assert "D2VR_OT_import_projections" in on["types"] and "D2VR_PT_main" in on["types"]
    assert on["import_menu"] == 1
    for _ in range(2):
        addon_utils.disable(ADDON, default_set=True)
        off = footprint()
        assert off["types"] == [], off["types"]
        assert not off["object_prop"] and not off["scene_prop"]
        assert all(not v for v in off["handlers"].values()), off["handlers"]
        assert off["import_menu"] == 0
        addon_utils.enable(ADDON, default_set=True, handle_error=None)
        assert addon_utils.check(ADDON) == (True, True)
        assert footprint() == on


@pytest.mark.blender_binary
def test_without_native_module_only_preferences_register(tmp_path):
    """A copy of the add-on without its bundled d2vr/, in a fresh Blender with no d2vr on the path."""
    addon = os.environ.get("D2VR_TEST_ADDON")
    blender = bpy.app.binary_path
    scripts = tmp_path / "scripts" / "addons"
    shutil.copytree(addon, scripts / ADDON, ignore=shutil.ignore_patterns("d2vr", "__pycache__"))
    probe = tmp_path / "probe.py"
    probe.write_text(
        "import addon_utils, bpy, sys\n"
        f"addon_utils.enable('{ADDON}', default_set=True, handle_error=None)\n"
        f"ok = addon_utils.check('{ADDON}') == (True, True)\n"
        f"prefs = bpy.context.preferences.addons['{ADDON}'].preferences\n"
        "mod = sys.modules['d2vr_blender.native']\n"
        "print('RESULT', ok, type(prefs).__name__, hasattr(bpy.types, 'D2VR_OT_import_projections'),\n"
        "      hasattr(bpy.types.Object, 'd2vr'), repr(mod.error()[:60]))\n")
    env = dict(os.environ, BLENDER_USER_SCRIPTS=str(tmp_path / "scripts"))
    env.pop("PYTHONPATH", None)
    out = subprocess.run([blender, "-b", "--factory-startup", "-noaudio", "--python-exit-code", "1", "--python",
                          str(probe)], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
    line = [ln for ln in out.stdout.splitlines() if ln.startswith("RESULT")]
    assert line, out.stdout + out.stderr
    assert line[0].startswith("RESULT True D2VR_AP_preferences False False"), line[0]
    assert "d2vr" in line[0]


def test_extension_without_native_module_only_preferences_register(tmp_path):
    """Blender as a module: the installed extension re-zipped without d2vr (no d2vr/ folder, no
    wheels/ and no `wheels` in its manifest), installed as an extension in a fresh bpy process:
    it enables, registers only its preferences and says why."""
    import re
    import zipfile

    if not is_bpy_module():
        pytest.skip("the extension install of Blender 4.2+ as a Python module (3.4: the test above)")
    ext = os.environ["D2VR_TEST_ADDON"]
    pkg_id = os.path.basename(ext)
    stripped = tmp_path / f"{pkg_id}.zip"
    with zipfile.ZipFile(stripped, "w") as z:
        for dirpath, dirs, files in os.walk(ext):
            dirs[:] = [d for d in dirs if d not in ("d2vr", "wheels", "__pycache__")]
            for f in files:
                full = os.path.join(dirpath, f)
                rel = os.path.relpath(full, ext)
                text = open(full, "rb").read()
                if rel == "blender_manifest.toml":
                    text = re.sub(rb"(?ms)^wheels\s*=\s*\[.*?\]\s*$", b"", text)
                z.writestr(rel, text)
    module = f"bl_ext.user_default.{pkg_id}"
    probe = tmp_path / "probe.py"
    probe.write_text(
        "import bpy\nimport addon_utils, sys\n"  # bpy first: it puts Blender's modules on sys.path
        f"r = bpy.ops.extensions.package_install_files(filepath={str(stripped)!r}, repo='user_default', "
        "enable_on_install=True)\n"
        f"ok = r == {{'FINISHED'}} and addon_utils.check({module!r}) == (True, True)\n"
        f"prefs = bpy.context.preferences.addons[{module!r}].preferences\n"
        f"mod = sys.modules[{module + '.native'!r}]\n"
        "print('RESULT', ok, type(prefs).__name__, hasattr(bpy.types, 'D2VR_OT_import_projections'),\n"
        "      hasattr(bpy.types.Object, 'd2vr'), repr(mod.error()[:60]))\n")
    home = tmp_path / "home"
    env = dict(os.environ, HOME=str(home), BLENDER_USER_RESOURCES=str(home / "blender"),
               BLENDER_USER_CONFIG=str(home / "config"), BLENDER_USER_SCRIPTS=str(home / "scripts"))
    out = subprocess.run([sys.executable, str(probe)], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
    line = [ln for ln in out.stdout.splitlines() if ln.startswith("RESULT")]
    assert line, out.stdout + out.stderr
    assert line[0].startswith("RESULT True D2VR_AP_preferences False False"), line[0]
    assert "d2vr" in line[0]


def test_registered_engine_and_menus():
    assert "D2VR" in {getattr(e, "bl_idname", "") for e in bpy.types.RenderEngine.__subclasses__()}
    bpy.context.scene.render.engine = "D2VR"
    assert bpy.context.scene.render.engine == "D2VR"


def test_only_d2vr_and_addon_user_errors_are_reported_others_propagate():
    """Operators report d2vr.Error (not InternalError) and the add-on's own UserError classes; a
    plain ValueError or OSError is a bug and keeps its traceback (issue 11)."""
    import pytest

    from d2vr_blender import cache, camera, native
    from d2vr_blender.operators.common import reports_user_errors

    d2vr = native.module()
    for e in (d2vr.InvalidArgument("x"), d2vr.IoError("x"), d2vr.Cancelled("x"), camera.CameraError("x"),
              cache.SourceMissing("x"), native.InvalidInput("x"), native.FileError("x")):
        assert native.is_user_error(e), type(e).__name__
    for e in (ValueError("x"), OSError("x"), FileNotFoundError("x"), MemoryError(), TypeError("x"),
              d2vr.InternalError("x")):
        assert not native.is_user_error(e), type(e).__name__
    assert issubclass(native.InvalidInput, ValueError) and issubclass(native.FileError, OSError)

    class Op:
        def __init__(self):
            self.reports = []

        def report(self, kind, msg):
            self.reports.append((kind, msg))

    def raising(exc):
        @reports_user_errors
        def execute(self, context):
            raise exc
        return execute

    op = Op()
    assert raising(camera.CameraError("no camera"))(op, None) == {"CANCELLED"}
    assert op.reports == [({"ERROR"}, "no camera")]
    with pytest.raises(ValueError, match="a bug"):
        raising(ValueError("a bug"))(op, None)
    with pytest.raises(OSError, match="a bug"):
        raising(OSError("a bug"))(op, None)
