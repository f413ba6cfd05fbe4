# SPDX-License-Identifier: GPL-3.0-or-later
"""What every D2VR operator shares: user errors become reports, bugs keep their traceback."""
from __future__ import annotations

import functools

from .. import native


def _report(self, context, e: BaseException):
    if not native.is_user_error(e):
        raise e
    self.report({"ERROR"}, str(e) or type(e).__name__)
    cleanup = getattr(self, "cleanup", None)
    if cleanup is not None:
        cleanup(context)
    return {"CANCELLED"}


def reports_user_errors(method):
    """Decorates execute(self, context) / invoke and modal(self, context, event): a D2VR user
    error (bad file, bad value) becomes self.report({'ERROR'}, message) and {'CANCELLED'};
    anything else propagates with its traceback. (Blender checks the argument count, so the
    wrapper keeps the method's signature.)"""
    if method.__code__.co_argcount == 3:
        @functools.wraps(method)
        def wrapper3(self, context, event):
            try:
                return method(self, context, event)
            except Exception as e:  # noqa: BLE001 - filtered by is_user_error, re-raised otherwise
                return _report(self, context, e)
        return wrapper3

    @functools.wraps(method)
    def wrapper2(self, context):
        try:
            return method(self, context)
        except Exception as e:  # noqa: BLE001
            return _report(self, context, e)
    return wrapper2


def active_volume(context):
    """The active object if it is a D2VR volume, else None."""
    obj = getattr(context, "active_object", None)
    if obj is None and getattr(context, "view_layer", None) is not None:
        obj = context.view_layer.objects.active  # timer and script contexts have no active_object
    if obj is not None and getattr(obj, "d2vr", None) is not None and obj.d2vr.is_volume:
        return obj
    return None


class OnActiveVolume:
    """Mixin of the operators that act on the active D2VR object: unavailable without one."""

    @classmethod
    def poll(cls, context):
        return active_volume(context) is not None
