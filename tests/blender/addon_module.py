# SPDX-License-Identifier: GPL-3.0-or-later
"""The add-on's module name in the running Blender, and `d2vr_blender` as an alias of it.

Blender 3.4 loads the add-on as the legacy add-on `d2vr_blender`; Blender 4.2+ installs the zip
as an extension, whose module is `bl_ext.<repo>.d2vr_blender`. The tests are written once against
`d2vr_blender` (``from d2vr_blender import cache``): under an extension, `install_alias` makes
every `d2vr_blender[.x]` import return the extension's own module object (never a second copy of
its files, which would register its classes twice).
"""
from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import os
import sys

ALIAS = "d2vr_blender"
#: What addon_utils knows the add-on as (set by run_bpy.py for an extension).
ADDON = os.environ.get("D2VR_TEST_ADDON_MODULE", ALIAS)


class _Alias(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    def __init__(self, real: str):
        self.real = real

    def _real_name(self, name: str) -> str:
        return self.real + name[len(ALIAS):]

    def find_spec(self, name, path=None, target=None):
        if name != ALIAS and not name.startswith(ALIAS + "."):
            return None
        return importlib.util.spec_from_loader(name, self)

    def create_module(self, spec):
        module = importlib.import_module(self._real_name(spec.name))
        self._spec = module.__spec__  # the import system overwrites __spec__; exec_module restores it
        return module

    def exec_module(self, module):
        module.__spec__ = self._spec


def install_alias(real: str) -> None:
    """Imports of d2vr_blender[.x] give the modules of `real`[.x] (no-op when they are the same)."""
    if real == ALIAS or any(isinstance(f, _Alias) for f in sys.meta_path):
        return
    sys.meta_path.insert(0, _Alias(real))


def refresh_alias() -> None:
    """Drops aliases whose real module was replaced (an add-on disabled and enabled again)."""
    if ADDON == ALIAS:
        return
    for name in [n for n in sys.modules if n == ALIAS or n.startswith(ALIAS + ".")]:
        if sys.modules.get(ADDON + name[len(ALIAS):]) is not sys.modules[name]:
            del sys.modules[name]


def is_bpy_module() -> bool:
    """Blender as a Python module (pip's bpy): no Blender executable to start."""
    return os.environ.get("D2VR_TEST_BPY") == "1"
