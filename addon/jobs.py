# SPDX-License-Identifier: GPL-3.0-or-later
"""Background jobs: long native work (loading and filtering, octree, render, grid export,
comparison) on a worker thread while Blender's UI keeps running.

A job is a function work(job) that only calls the d2vr package (whose long calls release the
GIL) and numpy: it never touches bpy. Everything that reads or writes bpy happens before it
starts and after it ends, on the main thread. The main thread polls: an operator that started a
job runs modal (JobOperator: a window timer, Blender's progress cursor, a status-bar line, Esc
cancels) and a job started without an operator (the preview loading data after a file is
reopened) is polled by one bpy.app.timers function here.

Cancelling sets the job's d2vr.CancelFlag and makes its progress callback return False, which
the native calls that take a progress callback or cancel flag (render, GridField.reconstruct,
MinMaxOctree.build, export_vdb, scan) stop at; calls without one (load_projection_set,
ProjectionField) run to their end and their result is dropped. A cancel is reported as INFO.

One job of a kind per object: a second start raises JobBusy (a user error, so the operator
reports it). In background mode (`blender -b`, scripts, tests) jobs run synchronously.
"""
from __future__ import annotations

import threading
import time
from typing import Any, Callable

import bpy

from . import native

#: Seconds between two polls of a running job (progress, status line, completion).
POLL_S = 0.05
#: Seconds between two changes of the status-bar line: each change redraws the window, which costs
#: seconds on a software OpenGL (Mesa llvmpipe) under load.
STATUS_S = 1.0


class JobBusy(native.UserError, RuntimeError):
    """A job of the same kind is already running for that object."""


class JobCancelled(native.UserError, RuntimeError):
    """The job was cancelled (Esc); reported as INFO."""


class Job:
    """One piece of work on a worker thread (or run at once in background mode)."""

    def __init__(self, kind: str, key: str, label: str, work: Callable[["Job"], Any]) -> None:
        self.kind, self.key, self.label = kind, key, label
        self.work = work
        self.progress = 0.0
        self.stage = label
        self.started = time.perf_counter()
        self.result: Any = None
        self.error: BaseException | None = None
        self.cancelled = False
        self.flag = native.module().CancelFlag()
        self._thread: threading.Thread | None = None

    # -- called from the worker
    def report_progress(self, fraction: float, stage: str | None = None) -> bool:
        """A native progress callback: records the fraction; False (stop) once cancelled."""
        self.progress = min(1.0, max(0.0, float(fraction)))
        if stage is not None:
            self.stage = stage
        return not self.cancelled

    def sub_progress(self, lo: float, hi: float, stage: str | None = None) -> Callable[[float], bool]:
        """A progress callback for one step of the work, mapped onto [lo, hi] of the whole."""
        if stage is not None:
            self.stage = stage

        def cb(f: float) -> bool:
            return self.report_progress(lo + (hi - lo) * float(f))
        return cb

    def check(self) -> None:
        """Between steps of the work: stops it if it was cancelled."""
        if self.cancelled:
            raise JobCancelled(f"D2VR: {self.label} cancelled")

    def _run(self) -> None:
        try:
            self.result = self.work(self)
        except BaseException as e:  # handed to the main thread by outcome()
            self.error = e

    # -- called from the main thread
    def start(self) -> None:
        if bpy.app.background:
            self._run()
            return
        self._thread = threading.Thread(target=self._run, name=f"d2vr-{self.kind}", daemon=True)
        self._thread.start()

    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def cancel(self) -> None:
        self.cancelled = True
        self.flag.set()

    def seconds(self) -> float:
        return time.perf_counter() - self.started

    def status(self) -> str:
        return f"D2VR: {self.stage} {100 * self.progress:.0f} % ({self.seconds():.1f} s) - Esc to cancel"

    def outcome(self):
        """The work's result; raises JobCancelled if it was cancelled, else what the work raised."""
        if self.cancelled or is_cancel(self.error):
            raise JobCancelled(f"D2VR: {self.label} cancelled after {self.seconds():.1f} s")
        if self.error is not None:
            raise self.error
        return self.result


def is_cancel(e: BaseException | None) -> bool:
    if e is None:
        return False
    if isinstance(e, JobCancelled):
        return True
    cancelled = getattr(native.load(), "Cancelled", None)
    return cancelled is not None and isinstance(e, cancelled)


_running: dict[tuple[str, str], Job] = {}
_watched: list[tuple[Job, Callable[[Job], None]]] = []


def running(kind: str, key: str) -> Job | None:
    """The running job of that kind for that object key, if any."""
    return _running.get((kind, key))


def refuse_if_busy(kind: str, key: str, name: str = "") -> None:
    """JobBusy if a job of that kind runs for that object key."""
    other = _running.get((kind, key))
    if other is not None:
        raise JobBusy(f"D2VR: the {other.label} is still running ({100 * other.progress:.0f} %); "
                      f"wait for it, or press Esc over its window to cancel it, before starting another")


def begin(kind: str, key: str, label: str, work: Callable[[Job], Any], name: str = "") -> Job:
    """Starts a job (synchronously in background mode); JobBusy if one of that kind runs for key."""
    refuse_if_busy(kind, key, name)
    job = Job(kind, key, label, work)
    _running[(kind, key)] = job
    try:
        job.start()
    finally:
        if not job.running():
            _running.pop((kind, key), None)
    return job


def end(job: Job) -> None:
    """Forgets a finished job (its kind may start again for that object)."""
    if _running.get((job.kind, job.key)) is job:
        del _running[(job.kind, job.key)]


def watch(job: Job, on_done: Callable[[Job], None]) -> None:
    """Calls on_done(job) on the main thread once the job ends (polled by a bpy.app.timers function)."""
    if not job.running():
        end(job)
        on_done(job)
        return
    _watched.append((job, on_done))
    if not bpy.app.timers.is_registered(_poll_watched):
        bpy.app.timers.register(_poll_watched, first_interval=POLL_S)


def _poll_watched():
    for item in list(_watched):
        job, on_done = item
        if job.running():
            continue
        _watched.remove(item)
        end(job)
        on_done(job)
    return POLL_S if _watched else None


def cancel_all() -> None:
    """Cancels every running job (unregister, loading another file)."""
    for job in list(_running.values()):
        job.cancel()


def tag_redraw(types=("VIEW_3D", "PROPERTIES", "IMAGE_EDITOR")) -> None:
    wm = bpy.context.window_manager
    for window in getattr(wm, "windows", ()):
        for area in window.screen.areas:
            if area.type in types:
                area.tag_redraw()


class JobOperator:
    """Mixin of operators whose work runs as a job: call `self.run_job(context, ...)` from execute or
    invoke. In the UI (self.use_job set by invoke) it goes modal: progress, status line, Esc; else
    the work runs at once. `finish(context, job)` then runs on the main thread with job.outcome()
    available and returns the operator's result; `cleanup(context)`, if defined, undoes what was
    made before the job after a cancel or an error."""

    job_kind = "job"

    def run_job(self, context, key: str, label: str, work: Callable[[Job], Any], name: str = "",
                use_job: bool = False):
        if not use_job or bpy.app.background:  # synchronous: background mode, scripts
            refuse_if_busy(self.job_kind, key, name)
            job = self._job = Job(self.job_kind, key, label, work)
            job._run()
            return self._complete(context, job)
        self._job = begin(self.job_kind, key, label, work, name)
        wm = context.window_manager
        wm.progress_begin(0.0, 1.0)
        self._timer = wm.event_timer_add(POLL_S * 2, window=context.window)
        wm.modal_handler_add(self)
        self._status_at = time.perf_counter()
        self._status(context, self._job.status())
        return {"RUNNING_MODAL"}

    def _status(self, context, text: str | None) -> None:
        ws = getattr(context, "workspace", None)
        if ws is not None and getattr(context, "window", None) is not None:
            ws.status_text_set(text)

    def _stop(self, context) -> None:
        wm = context.window_manager
        if getattr(self, "_timer", None) is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
        wm.progress_end()
        self._status(context, None)

    def modal(self, context, event):
        job = self._job
        if event.type == "ESC" and event.value == "PRESS":
            job.cancel()
            return {"RUNNING_MODAL"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        context.window_manager.progress_update(job.progress)
        now = time.perf_counter()
        if now - getattr(self, "_status_at", 0.0) >= STATUS_S:
            self._status_at = now
            self._status(context, job.status())
        if job.running():
            return {"RUNNING_MODAL"}
        self._stop(context)
        end(job)
        return self._complete(context, job)

    def cancel(self, context):  # Blender ends the operator (window closed, file loaded)
        if getattr(self, "_job", None) is not None:
            self._job.cancel()
            end(self._job)
        self._stop(context)

    def _complete(self, context, job: Job):
        try:
            job.outcome()
            return self.finish(context, job)
        except Exception as e:  # noqa: BLE001 - cancel: INFO; user errors: ERROR; bugs re-raised
            if isinstance(e, JobCancelled):
                self.report({"INFO"}, str(e))
            elif native.is_user_error(e):
                self.report({"ERROR"}, str(e) or type(e).__name__)
            else:
                raise
            cleanup = getattr(self, "cleanup", None)
            if cleanup is not None:
                cleanup(context)
            return {"CANCELLED"}
        finally:
            tag_redraw()
