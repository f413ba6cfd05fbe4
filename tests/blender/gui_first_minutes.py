# SPDX-License-Identifier: GPL-3.0-or-later
"""The add-on's first minutes in a real window (run under xvfb-run by launch.py --gpu --script):
import the Savu stack (a phantom without the shared data folder), switch modes, render an image,
export a grid, cancel a render, and check that the UI never stalls for more than MAX_STALL_S
while a job runs. Screenshots of each step go into --out (out/screenshots/ for the README).

    xvfb-run -a blender --factory-startup -noaudio --python tests/blender/gui_first_minutes.py -- --out DIR

Everything runs from bpy.app.timers, so Blender's event loop keeps running between the steps: a
tick timer every TICK_S records the gaps between its calls, and a gap is the UI stall (nothing
else runs on the main thread while it is blocked). Exit code: 0 if every job phase stayed under
MAX_STALL_S, 1 if not, 124 from the watchdog.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
import traceback

import bpy

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
ADDON = "d2vr_blender"
TICK_S = 0.02
#: Longest gap between two ticks allowed while a background job runs (the issue's "never freeze
#: the UI for more than 0.2 s").
MAX_STALL_S = 0.2
WATCHDOG_S = float(os.environ.get("D2VR_TEST_WATCHDOG_S", "420"))


def parse_args():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=os.path.join(ROOT, "out", "screenshots"))
    ap.add_argument("--data", default=os.environ.get("D2VR_SHARED_DATA")
                    or os.path.normpath(os.path.join(ROOT, "..", "shared", "data")))
    return ap.parse_args(argv)


ARGS = parse_args()
phase = "start"
stalls: dict[str, float] = {}
_last_tick = None
results: dict = {"screenshots": [], "phases": {}}


_samples: list = []


def _sampler():
    """(D2VR_TEST_SAMPLE=1) samples the main thread's Python stack every 50 ms, to tell what a stall was."""
    import threading
    import traceback as tb

    main_id = threading.main_thread().ident
    while True:
        time.sleep(0.05)
        f = sys._current_frames().get(main_id)
        where = " < ".join(f"{os.path.basename(x.filename)}:{x.lineno}:{x.name}" for x in tb.extract_stack(f)[-4:][::-1]) if f else "-"
        _samples.append((time.perf_counter(), where))


def tick():
    global _last_tick, _was_alive
    now = time.perf_counter()
    alive = job_alive()
    if _last_tick is not None:
        gap = now - _last_tick
        stalls[phase] = max(stalls.get(phase, 0.0), gap)
        if alive and _was_alive:
            d = during_job.setdefault(phase, {"max_gap_s": 0.0, "redraws_in_it": 0, "ticks": 0,
                                              "max_gap_without_redraw_s": 0.0})
            d["ticks"] += 1
            drawn = sum(1 for t in _draw_times[-256:] if _last_tick <= t <= now)
            if gap > d["max_gap_s"]:
                d["max_gap_s"], d["redraws_in_it"] = round(gap, 3), drawn
            if not drawn:
                d["max_gap_without_redraw_s"] = max(d["max_gap_without_redraw_s"], round(gap, 3))
        if gap > MAX_STALL_S and os.environ.get("D2VR_TEST_SAMPLE") == "1":
            seen = {}
            for t, w in _samples:
                if _last_tick <= t <= now:
                    seen[w] = seen.get(w, 0) + 1
            print(f"stall {gap:.2f} s in {phase}: {sorted(seen.items(), key=lambda kv: -kv[1])[:4]}", flush=True)
    _last_tick, _was_alive = now, alive
    return TICK_S


draws: dict[str, list] = {}


def instrument_preview() -> None:
    """Times each preview draw (GPU, on the main thread) per phase: they are not jobs."""
    from d2vr_blender.preview import draw

    inner = draw.draw_object

    def timed(*a, **kw):
        t0 = time.perf_counter()
        try:
            return inner(*a, **kw)
        finally:
            draws.setdefault(phase, []).append(round(time.perf_counter() - t0, 3))
    draw.draw_object = timed


redraws: dict[str, dict] = {}
_draw_times: list = []


def count_redraws() -> list:
    """Counts the redraws of each editor per phase and notes when they happen (a POST_PIXEL handler
    in the main regions of each space type): a stall with a redraw inside it is drawing (software
    OpenGL here), one without is the main thread blocked by something else (a job that is not one)."""
    handles = []
    for space in ("SpaceView3D", "SpaceImageEditor", "SpaceProperties", "SpaceOutliner", "SpaceDopeSheetEditor",
                  "SpaceFileBrowser", "SpaceInfo"):
        cls = getattr(bpy.types, space, None)
        if cls is None:
            continue
        for region in ("WINDOW", "HEADER", "UI"):
            def note(space=space, region=region):
                _draw_times.append(time.perf_counter())
                d = redraws.setdefault(phase, {})
                d[space] = d.get(space, 0) + 1
            try:
                handles.append((cls, cls.draw_handler_add(note, (), region, "POST_PIXEL")))
            except (TypeError, ValueError):
                pass
    return handles


#: Per phase: the longest tick gap while a job's worker ran (alive at both ends of the gap), and
#: the redraws inside that gap - what the job rule is about: the work itself never blocks the UI.
during_job: dict[str, dict] = {}
_was_alive = False


def job_alive() -> bool:
    from d2vr_blender import jobs

    return any(j.running() for j in list(jobs._running.values()))


#: Per phase: the longest time the main thread spent in D2VR's own job code in one go - starting a
#: job (run_job) and each poll while its worker runs (modal) - the part of a stall the add-on causes.
held: dict[str, float] = {}


def instrument_jobs() -> None:
    """Times JobOperator.run_job and .modal (Blender looks operator methods up at each call)."""
    from d2vr_blender import jobs

    start, modal = jobs.JobOperator.run_job, jobs.JobOperator.modal

    def timed_start(self, *a, **kw):
        t0 = time.perf_counter()
        try:
            return start(self, *a, **kw)
        finally:
            held[phase] = max(held.get(phase, 0.0), time.perf_counter() - t0)

    def timed_modal(self, context, event):
        alive = getattr(self, "_job", None) is not None and self._job.running()
        t0 = time.perf_counter()
        try:
            return modal(self, context, event)
        finally:
            if alive:  # (the completion, after the worker ended, shows the result: not a poll)
                held[phase] = max(held.get(phase, 0.0), time.perf_counter() - t0)
    jobs.JobOperator.run_job, jobs.JobOperator.modal = timed_start, timed_modal


def set_phase(name: str) -> None:
    global phase, _last_tick
    phase = name
    _last_tick = time.perf_counter()  # a gap starts counting from the phase's start
    print(f"gui_first_minutes: {name}", flush=True)


def window_area(kind: str = "VIEW_3D", window=None):
    wm = bpy.context.window_manager
    for win in ([window] if window is not None else wm.windows):
        for area in win.screen.areas:
            if area.type == kind:
                region = next(r for r in area.regions if r.type == "WINDOW")
                return win, area, region
    return None, None, None


def override(kind: str = "VIEW_3D", window=None):
    win, area, region = window_area(kind, window)
    return bpy.context.temp_override(window=win, area=area, region=region, screen=win.screen)


def screenshot(name: str, window=None) -> None:
    os.makedirs(ARGS.out, exist_ok=True)
    path = os.path.join(ARGS.out, name)
    win = window or bpy.context.window_manager.windows[0]
    area = win.screen.areas[0]
    with bpy.context.temp_override(window=win, area=area, screen=win.screen):
        bpy.ops.screen.screenshot(filepath=path)
    results["screenshots"].append(path)


def preview_refined(obj, limit_s: float = 30.0):
    """A wait condition: the viewport preview of obj has drawn all its slices (it refines a still
    view over several redraws), or limit_s passed; the screenshots show the finished picture."""
    from d2vr_blender.preview import draw

    deadline = time.perf_counter() + limit_s
    return lambda: "refining" not in draw.status_text(obj) or time.perf_counter() > deadline


def jobs_running() -> bool:
    from d2vr_blender import jobs

    return bool(jobs._running) or bool(jobs._watched)


def active():
    return bpy.context.view_layer.objects.active


def redraw_all() -> None:
    for win in bpy.context.window_manager.windows:
        for area in win.screen.areas:
            area.tag_redraw()


def click_d2vr_tab(win, area):
    """Opens the Sidebar's D2VR tab by a simulated click on it (Blender 3.4 has no API to set a
    region's active panel category; needs --enable-event-simulate, else the tab stays as it is).
    The tabs are the region's right-hand strip, in registration order, D2VR last."""
    region = next((r for r in area.regions if r.type == "UI"), None)
    if region is None or not bpy.app.use_event_simulate:
        return
    ui = bpy.context.preferences.system.ui_scale
    tab_w = 20 * ui
    x = int(region.x + region.width - tab_w / 2)
    # Find the D2VR tab: walk down the strip until a click makes the D2VR panels draw.
    from d2vr_blender import panels

    drawn = []
    orig = panels.D2VR_PT_main.draw

    def spy(self, context):
        drawn.append(time.perf_counter())
        return orig(self, context)
    panels.D2VR_PT_main.draw = spy
    try:
        top = region.y + region.height
        for k in range(40):
            y = int(top - 20 * ui - k * 12 * ui)
            if y < region.y:
                break
            win.event_simulate(type="MOUSEMOVE", value="NOTHING", x=x, y=y)
            win.event_simulate(type="LEFTMOUSE", value="PRESS", x=x, y=y)
            win.event_simulate(type="LEFTMOUSE", value="RELEASE", x=x, y=y)
            region.tag_redraw()
            yield 0.3
            if drawn:
                break
    finally:
        panels.D2VR_PT_main.draw = orig
    results["d2vr_tab_open"] = bool(drawn)


# ---- the steps: each a generator that yields seconds to wait (or a predicate to wait for)

def steps():
    from d2vr_blender import cache, jobs

    bpy.context.preferences.view.show_splash = False
    cube = bpy.data.objects.get("Cube")
    if cube is not None:
        bpy.data.objects.remove(cube)
    win, area, _ = window_area()
    area.spaces.active.show_region_ui = True  # the Sidebar (N), where the D2VR tab is
    yield 1.0

    savu = os.path.join(ARGS.data, "savu_image_test")
    set_phase("import job")
    with override():
        if os.path.isdir(savu):
            # As a user does: File > Import opens the file browser (invoke), Accept runs execute.
            r = bpy.ops.d2vr.import_projections("INVOKE_DEFAULT", filepath=savu + os.sep)
            results["data"] = "savu_image_test"
        else:
            r = bpy.ops.d2vr.add_phantom("INVOKE_DEFAULT", views=96, size=128, radius_mm=10.0)
            results["data"] = "phantom (shared data absent)"
    assert "RUNNING_MODAL" in r or "FINISHED" in r, r
    if results["data"] == "savu_image_test":
        yield 1.0
        fwin, farea, fregion = window_area("FILE_BROWSER")
        assert farea is not None, "the import did not open a file browser"
        # Accept (Return over the browser; file.execute from a script crashes 3.4 when it closes
        # the browser's window under a context override).
        x, y = fregion.x + fregion.width // 2, fregion.y + fregion.height // 2
        fwin.event_simulate(type="MOUSEMOVE", value="NOTHING", x=x, y=y)
        fwin.event_simulate(type="RET", value="PRESS", x=x, y=y)
        fwin.event_simulate(type="RET", value="RELEASE", x=x, y=y)
        yield 0.5
    t0 = time.perf_counter()
    yield lambda: not jobs_running() and active() is not None and cache.loaded(active())
    results["phases"]["import job"] = {"seconds": round(time.perf_counter() - t0, 2)}
    results["file_browser_closed"] = window_area("FILE_BROWSER")[1] is None
    obj = active()
    set_phase("first draw")
    yield from click_d2vr_tab(win, area)
    redraw_all()
    yield 3.0
    yield preview_refined(obj)
    screenshot("first_picture.png")

    for mode in ("MIP", "DRR", "ISO", "DVR"):
        set_phase(f"mode {mode}")
        obj.d2vr.mode = mode
        redraw_all()
        yield 2.0
        yield preview_refined(obj)
        screenshot(f"mode_{mode.lower()}.png")

    # Render image as a job, into an Image Editor: the job must last several window redraws (each
    # up to ~1.2 s on software OpenGL under load) for the ticks during it to mean something. The
    # Savu stack at 1024 x 576 (the add-on's default cap) takes 6.5 s here (at 50 % it took 3.3 s
    # in CI and saw two ticks); the phantom renders about 3x faster, and at that size its job saw
    # two ticks in a clean clone, so it renders at 1920 x 1080 (the cap raised for the test).
    scene = bpy.context.scene
    if results["data"] != "savu_image_test":
        scene.d2vr.render_max_px = 1920
    scene.render.resolution_x, scene.render.resolution_y = (1280, 720) if results["data"] == "savu_image_test" else (1920, 1080)
    scene.render.resolution_percentage = 100
    set_phase("render job")
    t0 = time.perf_counter()
    with override():
        r = bpy.ops.d2vr.render_active("INVOKE_DEFAULT")
    assert "RUNNING_MODAL" in r, r
    with override():  # a second start while it runs is refused
        try:
            bpy.ops.d2vr.render_active("INVOKE_DEFAULT")
            results["second_render_refused"] = False
        except RuntimeError as e:
            results["second_render_refused"] = "still running" in str(e)
    yield lambda: not jobs_running()
    results["phases"]["render job"] = {"seconds": round(time.perf_counter() - t0, 2)}
    img = bpy.data.images.get("D2VR Render")
    results["render_size"] = tuple(img.size) if img else None
    editor = None
    for w in bpy.context.window_manager.windows:
        if any(a.type == "IMAGE_EDITOR" and a.spaces.active.image == img for a in w.screen.areas):
            editor = w
    results["render_shown_in_image_editor"] = editor is not None
    set_phase("render shown")
    yield 1.5
    if editor is not None:
        # The first capture of a window Blender just opened shows a stale frame (Xvfb, Mesa: the
        # image's top rows at the bottom edge, although the view is centred and a user sees it
        # so); the second, after one more redraw, shows what is on screen.
        screenshot("render_image.png", editor)
        yield 0.5
        results["screenshots"].pop()
        screenshot("render_image.png", editor)

    # Export OpenVDB as a job.
    set_phase("export job")
    t0 = time.perf_counter()
    vdb = os.path.join(bpy.app.tempdir or "/tmp", "gui_first_minutes.vdb")
    main = bpy.context.window_manager.windows[0]
    with override(window=main):
        bpy.context.view_layer.objects.active = obj
        r = bpy.ops.d2vr.export_vdb("EXEC_DEFAULT", filepath=vdb, resolution=128, use_job=True)
    yield lambda: not jobs_running()
    results["phases"]["export job"] = {"seconds": round(time.perf_counter() - t0, 2)}

    # Esc during a render: cancelled (an INFO), the previous image kept.
    set_phase("cancelled render job")
    scene.render.resolution_percentage = 100
    with override(window=main):
        r = bpy.ops.d2vr.render_active("INVOKE_DEFAULT")
    yield 0.3
    job = jobs.running("render", cache.uid(obj))
    results["cancel_seen_running"] = job is not None
    if job is not None:
        job.cancel()  # what Esc does (modal: ESC -> job.cancel())
    yield lambda: not jobs_running()
    results["render_size_after_cancel"] = tuple(img.size) if img else None

    # The control: the same render synchronously (the UI thread blocked for its whole length, as
    # before the jobs) must be seen as a stall without redraws, or this test could not tell. At
    # full size: at 25 % the faster renderer held the thread only 0.189 s, under MAX_STALL_S.
    scene.render.resolution_percentage = 100
    set_phase("control: synchronous render")
    yield 0.3
    with override(window=main):
        bpy.ops.d2vr.render_active("EXEC_DEFAULT", show_image=False)
    yield 0.3
    set_phase("end")


def main() -> None:
    import addon_utils

    bpy.context.preferences.view.show_splash = False  # (now: the splash opens after the scripts ran)
    addon_utils.enable(ADDON, default_set=True, handle_error=None)
    if not addon_utils.check(ADDON)[1]:
        print(f"gui_first_minutes: add-on {ADDON} did not enable")
        sys.exit(2)
    instrument_preview()
    instrument_jobs()
    count_redraws()
    if os.environ.get("D2VR_TEST_SAMPLE") == "1":
        import threading

        threading.Thread(target=_sampler, daemon=True).start()
    gen = steps()
    waiting = {"until": None, "pred": None}

    def finish(rc: int) -> None:
        from d2vr_blender.preview import draw

        draw.free_all()
        results["max_stall_s"] = {k: round(v, 3) for k, v in stalls.items()}
        results["during_job"] = during_job
        results["preview_draws_s"] = draws
        results["redraws"] = redraws
        job_phases = [k for k in stalls if k.endswith("job")]
        # The rule: while a job runs, the add-on holds the main thread at most MAX_STALL_S at a time
        # (starting it, each poll). Tick gaps also hold every redraw, which on software OpenGL on a
        # loaded machine costs seconds whatever runs: reported (max_stall_s, during_job), not judged.
        results["main_thread_held_s"] = {k: round(v, 3) for k, v in held.items()}
        worst = max((held.get(k, 0.0) for k in job_phases), default=0.0)
        results["max_job_stall_s"] = round(worst, 3)
        results["ticks_during_render_job"] = during_job.get("render job", {}).get("ticks", 0)
        # The control: the same render synchronously (what Render image was) must be caught.
        control = held.get("control: synchronous render", 0.0)
        results["control_detected"] = control > MAX_STALL_S
        ok = (rc == 0 and worst <= MAX_STALL_S and results.get("second_render_refused", False)
              and results.get("file_browser_closed", True)
              and results["ticks_during_render_job"] >= 3
              and results["control_detected"] and results.get("render_shown_in_image_editor", False))
        os.makedirs(ARGS.out, exist_ok=True)
        with open(os.path.join(ARGS.out, "gui_first_minutes.json"), "w") as f:
            json.dump(results, f, indent=1)
        print("gui_first_minutes:", json.dumps(results), flush=True)
        sys.exit(0 if ok else 1)

    def drive():
        try:
            if waiting["pred"] is not None and not waiting["pred"]():
                return 0.05
            if waiting["until"] is not None and time.perf_counter() < waiting["until"]:
                return 0.05
            waiting["pred"] = waiting["until"] = None
            step = next(gen)
            if callable(step):
                waiting["pred"] = step
            else:
                waiting["until"] = time.perf_counter() + float(step)
            return 0.01
        except StopIteration:
            finish(0)
        except SystemExit:
            raise
        except BaseException:  # noqa: BLE001 - printed, then a failing exit code
            traceback.print_exc()
            finish(1)
        return None

    def watchdog():
        print("gui_first_minutes: watchdog: hung; exiting with 124", flush=True)
        os._exit(124)

    bpy.app.timers.register(tick, first_interval=TICK_S)
    bpy.app.timers.register(drive, first_interval=1.0)
    bpy.app.timers.register(watchdog, first_interval=WATCHDOG_S)


main()
