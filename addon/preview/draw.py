# SPDX-License-Identifier: GPL-3.0-or-later
"""Viewport draw callback (stub; the slice renderer is in renderer.py)."""
from __future__ import annotations


def status_text(obj) -> str:
    return ""


def free_all() -> None:
    pass


def draw_callback() -> None:
    pass
