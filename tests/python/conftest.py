# SPDX-License-Identifier: GPL-3.0-or-later
"""Shared by the tests of the repository's scripts: load_script imports one of them by path
(scripts/ and tests/bench/ are not packages)."""
from __future__ import annotations

import importlib.util
import os

import pytest

ROOT = os.environ.get("D2VR_SOURCE_DIR") or os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _load(relpath: str):
    name = os.path.splitext(os.path.basename(relpath))[0]
    spec = importlib.util.spec_from_file_location(name, os.path.join(ROOT, relpath))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="session")
def load_script():
    """load_script("tests/bench/scaling_report.py") -> the module, run from the source tree."""
    return _load
