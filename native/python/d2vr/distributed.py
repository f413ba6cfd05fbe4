# SPDX-License-Identifier: GPL-3.0-or-later
"""Sort-last rendering of z-slabs, in one process or on Dask distributed (issue 14).

A frame is split into n z-slabs. Each slab task makes only its slab's rows (a source's
``make_slab(slab_task_input(first, end))``: a cut of an in-memory set sent with the task, rows
loaded from a file, or rows scanned from a phantom), builds a ProjectionField of them, and renders its segment of every ray on the unsplit render's sample
lattice (``d2vr.render_partial`` with the whole set's ``ViewDomain``) into a ``PartialImage``.
The client composites neighbours in a tree (``d2vr.composite``: DVR front over back, MIP max,
DRR sum, iso nearest hit) and finishes the image (``d2vr.finish_partial``). The result is
``d2vr.render``'s image to float rounding (DVR: as rendered with early_termination = 1, which the
slab tasks always use: a slab sees its own opacity only, so it cannot stop early).

    rgba, depth = d2vr.distributed.render(source, camera, settings, client=client, slabs=4)

A source gives the whole set's geometry (``domain()``, ``edges(n)``, ``rows(z0, z1, margin_mm,
apron_rows)``, ``shape()``, ``default_step_mm()``) and, per slab, ``slab_task_input(first, end)``
(what the task is sent) and ``make_slab(input)`` (run in the task: the rows as a ProjectionSet).

``client=None`` runs the same tasks here, one after another, each slab's field dropped before the
next is built: the local path for a set whose field exceeds the memory budget. With a Dask
``Client``, tasks are pure (the same inputs give the same image), so a task whose worker dies is
run again on another (Dask's own rescheduling; ``retries`` for exceptions) and the image does not
change.
"""
from __future__ import annotations

import copyreg
import math

import numpy as np

from . import _native as _n

__all__ = ["SetSource", "PhantomSource", "FileSource", "gaussian_phantom", "auto_slabs", "slab_bytes", "plan_slabs",
           "render_slab", "render", "render_frames", "tree_composite", "reconstruct", "reconstruct_slab"]


# ---- pickling of what a task carries (Dask ships tasks between processes)

def _object_from_state(cls, state):
    obj = cls()
    for k, v in state.items():
        setattr(obj, k, v)
    return obj


def _plain_state(obj, names):
    return {k: getattr(obj, k) for k in names}


_CAMERA = ("type", "matrix_world", "lens_mm", "sensor_width_mm", "sensor_height_mm", "sensor_fit", "shift_x",
           "shift_y", "ortho_scale", "resolution_x", "resolution_y", "clip_start_mm", "clip_end_mm")
_SHADING = ("ambient", "diffuse", "specular", "shininess", "light_camera")
_SETTINGS = ("mode", "step_mm", "iso_value", "refine_tolerance", "refine_max_iterations", "shade", "surface_color",
             "shading", "transfer", "dvr_shade", "early_termination", "preintegrated", "value_window", "culling",
             "octree_depth", "tile_size", "samples_per_batch", "pixel_stride", "refine_threshold", "background")


def _tf_from_state(table, vmin, vmax):
    return _n.TransferFunction.from_lut(table, vmin, vmax, "extinction")


def _parallel_geometry(g, **changes):
    """A copy of ParallelGeometry g with some members changed (e.g. center_v_px=...)."""
    m = {k: getattr(g, k) for k in ("angles_rad", "du_mm", "dv_mm", "cor_offset_px", "center_u_px", "center_v_px",
                                    "weighting")}
    m.update(changes)
    return _n.ParallelGeometry(m["angles_rad"], m["du_mm"], m["dv_mm"], m["cor_offset_px"], m["center_u_px"],
                               m["center_v_px"], m["weighting"])


def _reduce_set(s):
    # Cone sets travel as vectors (slab_subset makes those); parallel ones with their geometry.
    if s.beam == "parallel":
        geometry = s.geometry  # pickled by _reduce_parallel_geometry
    else:
        if s.circular_cone is not None:
            raise _n.InvalidArgument("pickling a circular cone-beam ProjectionSet: only parallel and vector "
                                     "geometries travel (slab_subset gives a vector geometry)")
        geometry = _n.ConeVectorGeometry(s.cone_views, s.short_scan)
    return _n.ProjectionSet, (s.data, geometry)


def _reduce_parallel_geometry(g):
    return _n.ParallelGeometry, (g.angles_rad, g.du_mm, g.dv_mm, g.cor_offset_px, g.center_u_px, g.center_v_px,
                                 g.weighting)


copyreg.pickle(_n.ConeVectorGeometry, lambda g: (_n.ConeVectorGeometry, (np.asarray(g.views), g.short_scan)))
copyreg.pickle(_n.Camera, lambda c: (_object_from_state, (_n.Camera, _plain_state(c, _CAMERA))))
copyreg.pickle(_n.Shading, lambda s: (_object_from_state, (_n.Shading, _plain_state(s, _SHADING))))
copyreg.pickle(_n.TransferFunction, lambda t: (_tf_from_state, (np.asarray(t.table), t.vmin, t.vmax)))
copyreg.pickle(_n.RenderSettings, lambda s: (_object_from_state, (_n.RenderSettings, _plain_state(s, _SETTINGS))))
copyreg.pickle(_n.ProjectionSet, _reduce_set)
copyreg.pickle(_n.ParallelGeometry, _reduce_parallel_geometry)


# ---- sources: the whole set's geometry on the client, a slab's rows in the task

class SetSource:
    """An in-memory ProjectionSet: each task is sent its slab's rows only (cut on the client)."""

    def __init__(self, projection_set):
        self.set = projection_set

    def domain(self):
        return _n.ViewDomain.of(self.set)

    def edges(self, n):
        return _n.slab_edges(self.set, n)

    def rows(self, z0, z1, margin_mm, apron_rows):
        return _n.slab_rows(self.set, z0, z1, margin_mm, apron_rows)

    def shape(self):
        return self.set.views, self.set.rows, self.set.cols

    def slab_task_input(self, first, end):
        """What the task receives: here the sub-set itself."""
        return _n.slab_subset(self.set, first, end)

    @staticmethod
    def make_slab(task_input):
        return task_input

    def default_step_mm(self):
        mid, half = self.set.rows // 2, min(4, self.set.rows // 2)
        return _n.default_step_mm(_n.ProjectionField(_n.slab_subset(self.set, mid - half, mid + max(half, 1))))


class _ParallelRows:
    """The whole detector of a parallel-beam scan as geometry alone (rows_total x cols with
    `geometry`): the domain, the slab edges and each slab's rows, without the data."""

    def __init__(self, geometry, rows, cols):
        self.rows_total, self.cols = rows, cols
        cu = geometry.center_u_px if not math.isnan(geometry.center_u_px) else 0.5 * cols
        cv = geometry.center_v_px if not math.isnan(geometry.center_v_px) else 0.5 * rows
        self.geometry = _parallel_geometry(geometry, center_u_px=cu, center_v_px=cv)
        # A one-row set with the whole detector's centre: the same view matrices (v = z / dv + c_v)
        # and the same u coverage; the whole detector's z range is parallel_covered_z_mm's.
        self._thin = _n.ProjectionSet(np.zeros((len(geometry.angles_rad), 1, cols), np.float32), self.geometry)

    def geometry_for_rows(self, first):
        return _parallel_geometry(self.geometry, center_v_px=self.geometry.center_v_px - first)

    def default_step_mm(self):
        return 0.5 * min(self.geometry.du_mm, self.geometry.dv_mm)

    def shape(self):
        return len(self.geometry.angles_rad), self.rows_total, self.cols

    def covered_z(self):
        return tuple(_n.parallel_covered_z_mm(self.geometry, self.rows_total))

    def domain(self):
        lo, hi = self._thin.covered_box_mm
        z = self.covered_z()
        return _n.ViewDomain(self._thin.matrices, self.rows_total, self.cols, (lo[0], lo[1], z[0]),
                             (hi[0], hi[1], z[1]), False)

    def edges(self, n):
        return _n.slab_edges(self.covered_z(), n)

    def rows(self, z0, z1, margin_mm, apron_rows):
        return _n.slab_rows(self.geometry, self.rows_total, z0, z1, margin_mm, apron_rows)


def gaussian_phantom(blobs, lo, hi):
    """A GaussianPhantom from plain numbers, [(centre xyz, sigma_mm, amplitude)], box lo, hi: with
    functools.partial, a phantom callable that pickles for PhantomSource."""
    return _n.GaussianPhantom([_n.Gaussian(list(c), s, a) for c, s, a in blobs], list(lo), list(hi))


class PhantomSource(_ParallelRows):
    """A synthetic parallel-beam scan that is never whole: a task scans its own rows of an analytic
    phantom (``phantom`` is a picklable zero-argument callable returning the AnalyticField). For
    benchmarks of sets larger than memory; the same rows as ``d2vr.scan`` of the whole set."""

    def __init__(self, phantom, geometry, rows, cols):
        super().__init__(geometry, rows, cols)
        self.phantom = phantom

    def slab_task_input(self, first, end):
        return (self.phantom, self.geometry_for_rows(first), end - first, self.cols)

    @staticmethod
    def make_slab(task_input):
        phantom, geometry, rows, cols = task_input
        return _n.scan(phantom(), geometry, rows, cols)


class FileSource(_ParallelRows):
    """A parallel-beam set on disk (manifest, folder or HDF5 file) that is never loaded whole.
    Here: a 1-row load for the detector's size, then a band of middle rows for the geometry and the
    centre of rotation (estimated there once, unless given). A task loads its own rows
    (``crop_rows``: raw files and HDF5 datasets read only those rows) with that centre, and sets
    the rows' place on the detector (center_v_px) from the whole detector's."""

    def __init__(self, path, band_rows=16, **load_options):
        import os
        self.path = os.path.abspath(os.fspath(path))
        for key in ("crop_rows", "bin"):
            if key in load_options:
                raise _n.InvalidArgument(f"FileSource: {key}= is not supported; the slabs choose the rows")
        self.options = dict(load_options)
        _, rep = _n.load_projection_set(self.path, **{**self.options, "crop_rows": (0, 1), "center_of_rotation_px": 1.0})
        if rep["beam"] != "parallel":
            raise _n.InvalidArgument(f"FileSource: {self.path} is a {rep['beam']}-beam set; expected parallel beam "
                                     "(load it and pass the ProjectionSet: its slabs travel as vector geometries)")
        rows = rep["raw_shape"][1]
        mid, half = rows // 2, max(1, min(band_rows, rows) // 2)
        first, end = max(0, mid - half), min(rows, mid + half + rows % 2)
        band, rep = _n.load_projection_set(self.path, **{**self.options, "crop_rows": (first, end)})
        self.center_raw_px = rep["center_of_rotation_px"]
        g = band.geometry
        # The band's c_v is the whole detector's minus `first` whether the manifest places z = 0 or
        # the detector's middle does (the band is centred on the middle row).
        whole = _parallel_geometry(g, center_v_px=g.center_v_px + first)
        super().__init__(whole, rows, band.cols)

    def slab_task_input(self, first, end):
        return (self.path, self.options, self.center_raw_px, first, end, self.geometry_for_rows(first))

    @staticmethod
    def make_slab(task_input):
        path, options, center, first, end, geometry = task_input
        sub, _ = _n.load_projection_set(path, **{**options, "crop_rows": (first, end), "center_of_rotation_px": center})
        # The loader's rows are the detector's: the geometry places them (its c_v may be the crop's middle).
        return _n.ProjectionSet(sub.data, geometry)


# ---- the slab tasks

def plan_slabs(source, n, step_mm, interpolation="linear"):
    """[(z0, z1, closed_top, first, end)] of n slabs: the rows each needs (two steps of margin:
    the sample a pair or step takes past the slab's end, and the iso refinement inside it)."""
    edges = source.edges(n)
    apron = _n.SLAB_APRON_ROWS_BSPLINE if interpolation == "bspline" else _n.SLAB_APRON_ROWS
    out = []
    for k in range(n):
        first, end = source.rows(edges[k], edges[k + 1], 2.0 * step_mm, apron)
        z0 = -math.inf if k == 0 else edges[k]
        z1 = math.inf if k + 1 == n else edges[k + 1]
        out.append((z0, z1, True, first, end))
    return out


def _cap_threads_to_worker():
    """Inside a Dask worker: d2vr's TBB loops use the worker's threads (nthreads), not every core
    of a machine several workers share."""
    try:
        from distributed import get_worker
        worker = get_worker()
    except (ImportError, ValueError):
        return
    n = int(getattr(worker, "nthreads", 0) or 0)
    if n > 0 and _n.max_threads() != n:
        _n.set_max_threads(n)


class _Opaque:
    """A task argument Dask passes through as it is (a tuple whose first item is callable would be
    read as a task of its own)."""

    def __init__(self, value):
        self.value = value


def render_slab(make_slab, task_input, lattice, cameras, settings, z0, z1, closed_top, interpolation="linear"):
    """One slab task: its rows -> ProjectionField -> a PartialImage per camera (the field built
    once; its octree reused by every frame). Pure: same inputs, same images."""
    if isinstance(task_input, _Opaque):
        task_input = task_input.value
    _cap_threads_to_worker()
    field = _n.ProjectionField(make_slab(task_input), interpolation=interpolation)
    return [_n.render_partial(field, c, settings, lattice, z0, z1, closed_top) for c in cameras]


def tree_composite(parts):
    """Composites a list of partial images of slabs in z order, neighbours first (a tree)."""
    parts = list(parts)
    if not parts:
        raise _n.InvalidArgument("tree_composite: no partial images")
    while len(parts) > 1:
        merged = [_n.composite(parts[k], parts[k + 1]) for k in range(0, len(parts) - 1, 2)]
        if len(parts) % 2:
            merged.append(parts[-1])
        parts = merged
    return parts[0]


def reconstruct_slab(make_slab, task_input, size_xy, lo, hi, z_index, nz, interpolation="linear"):
    """One grid task: the voxel planes [z_index[0], z_index[1]) of an nz-plane lattice over (lo, hi),
    reconstructed from the slab's rows -> [z][y][x] float32."""
    if isinstance(task_input, _Opaque):
        task_input = task_input.value
    _cap_threads_to_worker()
    field = _n.ProjectionField(make_slab(task_input), interpolation=interpolation)
    h = (hi[2] - lo[2]) / nz
    k0, k1 = z_index
    sub_lo = (lo[0], lo[1], lo[2] + k0 * h)
    sub_hi = (hi[0], hi[1], lo[2] + k1 * h if k1 < nz else hi[2])
    grid = _n.GridField.reconstruct(field, (size_xy[0], size_xy[1], k1 - k0), sub_lo, sub_hi, interpolation)
    return np.asarray(grid.data, dtype=np.float32)


def reconstruct(source, size, lo=None, hi=None, client=None, slabs="auto", interpolation="linear", retries=2):
    """FBP onto an nx x ny x nz grid over (lo, hi) (default: the whole set's covered box) in z-slabs
    of voxel planes, each task from its own rows -> [z][y][x] float32 (voxel centres at lo + (i +
    0.5) h, as GridField.reconstruct puts them). Write it with d2vr.export_vdb(data, path, lo=,
    hi=): one `density` grid in one file, written atomically."""
    if isinstance(source, _n.ProjectionSet):
        source = SetSource(source)
    nx, ny, nz = (int(v) for v in size)
    dom = source.domain()
    lo = tuple(dom.box_lo) if lo is None else tuple(lo)
    hi = tuple(dom.box_hi) if hi is None else tuple(hi)
    if isinstance(slabs, str) and slabs == "auto":
        workers = len(client.scheduler_info()["workers"]) if client is not None else 0
        slabs = auto_slabs(source, 0.0, at_least=max(1, 2 * workers), interpolation=interpolation)
    if isinstance(slabs, bool) or not isinstance(slabs, int) or slabs < 1:
        raise _n.InvalidArgument(f"distributed.reconstruct: slabs is {slabs!r}; expected an integer >= 1 or 'auto'")
    slabs = min(slabs, nz)
    h = (hi[2] - lo[2]) / nz
    apron = _n.SLAB_APRON_ROWS_BSPLINE if interpolation == "bspline" else _n.SLAB_APRON_ROWS
    tasks = []
    for k in range(slabs):
        k0, k1 = nz * k // slabs, nz * (k + 1) // slabs
        first, end = source.rows(lo[2] + k0 * h, lo[2] + k1 * h, 0.0, apron)
        tasks.append(((k0, k1), source.slab_task_input(first, end)))
    if client is None:
        parts = [reconstruct_slab(source.make_slab, x, (nx, ny), lo, hi, z, nz, interpolation) for z, x in tasks]
    else:
        futures = [client.submit(reconstruct_slab, source.make_slab, _Opaque(x), (nx, ny), lo, hi, z, nz, interpolation,
                                 pure=False, retries=retries) for z, x in tasks]
        parts = client.gather(futures)
    return np.concatenate(parts, axis=0)


def _step_mm(source, settings):
    """The unsplit render's step: settings.step_mm, or half the finest detector pitch (at the
    isocentre for cone beam: a ProjectionField of a few middle rows has the whole set's pitch)."""
    if settings.step_mm > 0:
        return settings.step_mm
    return source.default_step_mm()


def slab_bytes(shape, rows, interpolation="linear"):
    """What one slab task holds, estimated: its rows (float32) and what their field holds (the
    memory model, ProjectionField.estimate_bytes: tables with their row and column aprons)."""
    k, _, u = shape
    return 4.0 * k * rows * u + _n.ProjectionField.estimate_bytes((k, rows, u), interpolation)["held"]


def auto_slabs(source, step_mm, budget_bytes=None, at_least=1, interpolation="linear"):
    """The fewest slabs (>= at_least, doubling) whose largest task fits 80 % of budget_bytes
    (default: d2vr.memory_budget(), what one allocation may take now); at most one per row."""
    budget = 0.8 * (budget_bytes if budget_bytes is not None else _n.memory_budget()["bytes"])
    shape = source.shape()
    n = max(1, int(at_least))
    while True:
        rows = max(end - first for (_, _, _, first, end) in plan_slabs(source, n, step_mm, interpolation))
        if slab_bytes(shape, rows, interpolation) <= budget or n >= shape[1]:
            return n
        n = min(2 * n, shape[1])


def render(source, camera, settings=None, client=None, slabs="auto", interpolation="linear", retries=2):
    """The image of ``source`` (a SetSource, FileSource, PhantomSource or ProjectionSet) rendered in ``slabs``
    z-slabs -> (rgba (H, W, 4), depth (H, W) for iso or None). ``client``: a dask.distributed
    Client (tasks on its workers, composited here) or None (the tasks in this process).
    ``slabs="auto"``: the fewest whose largest task fits this process's memory budget (auto_slabs),
    and at least two per worker with a client."""
    return render_frames(source, [camera], settings, client, slabs, interpolation, retries)[0]


def render_frames(source, cameras, settings=None, client=None, slabs="auto", interpolation="linear", retries=2):
    """The images of an animation's cameras, [(rgba, depth)] in their order: one task per slab
    builds its field once and renders every frame's segment, and each frame composites its slabs."""
    if isinstance(source, _n.ProjectionSet):
        source = SetSource(source)
    cameras = list(cameras)
    if not cameras:
        raise _n.InvalidArgument("distributed.render_frames: no cameras; expected at least one")
    settings = _n.RenderSettings() if settings is None else settings
    if settings.pixel_stride != 1:  # render_partial refuses it too, but only inside every task
        raise _n.InvalidArgument(f"distributed.render_frames: RenderSettings.pixel_stride is {settings.pixel_stride}; "
                                 "expected 1 (slab images are composited pixel by pixel)")
    # Every slab steps as the unsplit render would (step_mm = 0: half the finest detector pitch).
    step = _step_mm(source, settings)
    if isinstance(slabs, str) and slabs == "auto":
        workers = len(client.scheduler_info()["workers"]) if client is not None else 0
        slabs = auto_slabs(source, step, at_least=max(1, 2 * workers), interpolation=interpolation)
    if isinstance(slabs, bool) or not isinstance(slabs, int) or slabs < 1:
        raise _n.InvalidArgument(f"distributed.render: slabs is {slabs!r}; expected an integer >= 1 or 'auto'")
    task_settings = _object_from_state(_n.RenderSettings, _plain_state(settings, _SETTINGS))
    task_settings.step_mm = step
    if task_settings.mode == "dvr":
        task_settings.early_termination = 1.0  # a slab sees its own opacity only (docs/rendering_model.md)
    lattice = source.domain()
    plan = plan_slabs(source, slabs, step, interpolation)
    inputs = [source.slab_task_input(first, end) for (_, _, _, first, end) in plan]
    if client is None:
        parts = [render_slab(source.make_slab, x, lattice, cameras, task_settings, z0, z1, closed, interpolation)
                 for x, (z0, z1, closed, _, _) in zip(inputs, plan)]
    else:
        # pure=False: every call renders afresh (no result of an earlier frame is reused); a task whose
        # worker dies is rescheduled by Dask all the same, and retries covers exceptions.
        futures = [client.submit(render_slab, source.make_slab, _Opaque(x), lattice, cameras, task_settings, z0, z1,
                                 closed, interpolation, pure=False, retries=retries)
                   for x, (z0, z1, closed, _, _) in zip(inputs, plan)]
        parts = client.gather(futures)
    return [_n.finish_partial(tree_composite([p[f] for p in parts]), settings) for f in range(len(cameras))]

