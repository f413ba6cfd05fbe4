# SPDX-License-Identifier: GPL-3.0-or-later
"""Runs the tests of tests/blender inside Blender (started by launch.py).

    blender -b --factory-startup -noaudio --python-exit-code 1 --python tests/blender/run.py -- [pytest args]

Enables the add-on (`d2vr_blender`, linked into the user scripts folder) and checks that it
really registered, then runs pytest on this folder. In background mode the tests marked `gpu`
are skipped; in GUI mode (D2VR_TEST_GPU=1, under xvfb-run) only they run, from a timer once the
window exists, and Blender quits with pytest's exit code. A watchdog stops a hung GUI run.
"""
from __future__ import annotations

import os
import sys
import traceback

import bpy

HERE = os.path.dirname(os.path.abspath(__file__))
ADDON = "d2vr_blender"


def pytest_args() -> list[str]:
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    gpu = os.environ.get("D2VR_TEST_GPU") == "1" and not bpy.app.background
    marker = ["-m", "gpu"] if gpu else ["-m", "not gpu"]
    return [HERE, "-q", "-p", "no:cacheprovider", "-W", "ignore::DeprecationWarning", *marker, *argv]


def enable_addon() -> None:
    import addon_utils

    if bpy.app.background:
        bpy.context.preferences.view.show_splash = False
    addon_utils.enable(ADDON, default_set=True, handle_error=None)
    loaded, enabled = addon_utils.check(ADDON)
    if not (loaded and enabled):
        raise RuntimeError(f"run.py: add-on {ADDON} did not enable (loaded={loaded}, enabled={enabled})")


def run() -> int:
    import pytest

    sys.path.insert(0, HERE)
    enable_addon()
    return int(pytest.main(pytest_args()))


def main() -> None:
    if bpy.app.background:
        sys.exit(run())

    # GUI: wait for the window, run, exit with the code (sys.exit from a timer keeps it).
    bpy.context.preferences.view.show_splash = False

    def go():
        rc = 1
        try:
            rc = run()
        except BaseException:  # noqa: BLE001 - printed, then a failing exit code
            traceback.print_exc()
        finally:
            from conftest import free_gpu  # GPU objects must go before Blender exits

            free_gpu()
        sys.exit(rc)

    def watchdog():
        print("run.py: watchdog: the GPU tests hung; exiting with 124", flush=True)
        os._exit(124)

    bpy.app.timers.register(go, first_interval=0.5)
    bpy.app.timers.register(watchdog, first_interval=float(os.environ.get("D2VR_TEST_WATCHDOG_S", "300")))


main()
