# SPDX-License-Identifier: GPL-3.0-or-later
"""Finds and imports the ``d2vr`` package (pure Python + the native module ``d2vr._native``).

Order: a ``d2vr`` already imported in this Blender (one copy of the native types per process),
then the copy bundled inside this add-on (``<add-on>/d2vr/``, placed there by ``make build``),
then whatever ``import d2vr`` finds on ``sys.path`` (Blender 4.2+ installs the extension's
``wheels/`` there; ``PYTHONPATH=build/python`` in development), then the release zip's wheel
unpacked by this module (Blender 3.4 installs the zip as a legacy add-on and ignores ``wheels/``).
The bundled copy is imported under its top-level name ``d2vr`` so scripts in Blender share the
same module. Nothing here touches bpy, so it is safe in background mode and at register time.
"""
from __future__ import annotations

import importlib
import importlib.util
import os
import shutil
import sys
import tempfile
import types
import zipfile

_module: types.ModuleType | None = None
_error: str = ""

#: Folder holding the bundled ``d2vr`` package.
BUNDLED_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "d2vr")
#: The release zip's wheels (listed in blender_manifest.toml).
WHEELS_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "wheels")


def _unpacked_wheel_dir() -> str:
    """A folder holding the d2vr wheel's contents, unpacked once (atomically) beside it.

    Blender 4.2+ installs an extension's wheels itself; Blender 3.4 does not, so the add-on does it
    for the one wheel it bundles. A wheel is a zip of the package as it sits in site-packages.
    """
    wheels = sorted(f for f in os.listdir(WHEELS_DIR) if f.startswith("d2vr-") and f.endswith(".whl"))
    if len(wheels) != 1:
        raise ImportError(f"{WHEELS_DIR}: expected one d2vr wheel, found {wheels}")
    wheel = os.path.join(WHEELS_DIR, wheels[0])
    target = os.path.join(WHEELS_DIR, ".unpacked", wheels[0][: -len(".whl")])
    if os.path.isfile(os.path.join(target, "d2vr", "__init__.py")):
        return target
    os.makedirs(os.path.dirname(target), exist_ok=True)
    tmp = tempfile.mkdtemp(dir=os.path.dirname(target), prefix=".tmp-")
    try:
        with zipfile.ZipFile(wheel) as z:
            for info in z.infolist():
                dest = os.path.realpath(os.path.join(tmp, info.filename))
                if not dest.startswith(os.path.realpath(tmp) + os.sep):
                    raise ImportError(f"{wheel}: member {info.filename!r} leaves the wheel's folder")
            z.extractall(tmp)
            for info in z.infolist():  # zipfile drops the mode bits the loader needs on .so files
                mode = (info.external_attr >> 16) & 0o777
                if mode:
                    os.chmod(os.path.join(tmp, info.filename), mode)
        try:
            os.rename(tmp, target)
        except OSError:
            if not os.path.isfile(os.path.join(target, "d2vr", "__init__.py")):
                raise  # not "another Blender unpacked it first"
    finally:
        if os.path.isdir(tmp):
            shutil.rmtree(tmp, ignore_errors=True)
    return target


def _import_from_wheel() -> types.ModuleType:
    site = _unpacked_wheel_dir()
    if site not in sys.path:
        sys.path.append(site)
    return importlib.import_module("d2vr")


def _import_bundled() -> types.ModuleType:
    init = os.path.join(BUNDLED_DIR, "__init__.py")
    spec = importlib.util.spec_from_file_location("d2vr", init, submodule_search_locations=[BUNDLED_DIR])
    if spec is None or spec.loader is None:
        raise ImportError(f"cannot make an import spec for {init}")
    module = importlib.util.module_from_spec(spec)
    sys.modules["d2vr"] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        sys.modules.pop("d2vr", None)
        raise
    return module


def load() -> types.ModuleType | None:
    """Imports d2vr once; returns it, or None with :func:`error` telling why."""
    global _module, _error
    if _module is not None:
        return _module
    attempts = []
    try:
        if "d2vr" in sys.modules and hasattr(sys.modules["d2vr"], "ProjectionSet"):
            _module = sys.modules["d2vr"]
        elif os.path.isfile(os.path.join(BUNDLED_DIR, "__init__.py")):
            try:
                _module = _import_bundled()
            except ImportError as e:
                attempts.append(f"bundled copy {BUNDLED_DIR}: {e}")
        if _module is None:
            try:
                _module = importlib.import_module("d2vr")
            except ImportError as e:
                attempts.append(f"import d2vr from sys.path: {e}")
        if _module is None and os.path.isdir(WHEELS_DIR):
            try:
                _module = _import_from_wheel()
            except (ImportError, OSError, zipfile.BadZipFile) as e:
                attempts.append(f"wheel in {WHEELS_DIR}: {e}")
    except OSError as e:  # e.g. a missing shared library of the native module
        attempts.append(str(e))
    if _module is not None and not hasattr(_module, "ProjectionSet"):
        attempts.append(f"{getattr(_module, '__file__', '?')} is not the D2VR package (no ProjectionSet)")
        _module = None
    if _module is None:
        _error = "; ".join(attempts) or "d2vr package not found"
    else:
        _error = ""
    return _module


def module() -> types.ModuleType:
    """The d2vr module; raises RuntimeError with the reason if it could not be imported."""
    m = load()
    if m is None:
        raise RuntimeError(f"D2VR native module unavailable: {_error}")
    return m


def error() -> str:
    """Why the native module could not be loaded ('' if it was)."""
    return _error


def location() -> str:
    """Where the loaded d2vr package lives ('' if not loaded)."""
    return os.path.dirname(getattr(_module, "__file__", "") or "") if _module else ""


class UserError(Exception):
    """A mistake in the user's scene, settings or files that the add-on itself finds (the d2vr
    package raises d2vr.Error for those it finds). Each subclass also derives from the matching
    builtin, as d2vr's errors do."""


class InvalidInput(UserError, ValueError):
    """A setting or data the add-on refuses (a transfer function range upside down, ...)."""


class FileError(UserError, OSError):
    """A file operation of the add-on itself failed (a temporary folder it makes, ...)."""


def is_user_error(exc: BaseException) -> bool:
    """Whether an exception is a D2VR user error (reported in the UI) rather than a bug.

    d2vr.Error subclasses other than InternalError, and the add-on's own UserError, are user
    errors; everything else (InternalError, a plain ValueError, OSError or TypeError, ...) is a
    bug and must propagate with its traceback. Where a file operation of the add-on itself can
    fail, it raises FileError (a UserError) from the OSError.
    """
    if isinstance(exc, UserError):
        return True
    m = _module
    if m is not None:
        internal = getattr(m, "InternalError", None)
        if internal is not None and isinstance(exc, internal):
            return False
        base = getattr(m, "Error", None)
        if base is not None and isinstance(exc, base):
            return True
    return False
