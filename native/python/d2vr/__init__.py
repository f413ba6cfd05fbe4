# SPDX-License-Identifier: GPL-3.0-or-later
"""D2VR: render CT data straight from its filtered projections.

The numerics live in the native module ``d2vr._native``; this package re-exports it and adds
small pure-Python helpers (argument parsing, progress bars, reports).
"""
from ._native import *  # noqa: F401,F403
from ._native import __doc__ as _native_doc  # noqa: F401

__version__ = "0.1.0"
