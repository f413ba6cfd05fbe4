# SPDX-License-Identifier: GPL-3.0-or-later
"""Z-slabs, sort-last compositing and Dask distributed (issue 14): the composite of slab renders
equals the single-field render in every mode, orthographic and perspective; a 2-worker
LocalCluster on loopback gives the same image; a worker killed mid-render changes nothing."""
import pickle

import numpy as np
import pytest

import d2vr
import d2vr.distributed as dd

TOL = 1e-5  # float rounding of v = z / dv + c_v in the slab's field, and of the composite


def blobs():
    return d2vr.GaussianPhantom([d2vr.Gaussian([0.2, 0.0, 0.1], 0.3, 1.0), d2vr.Gaussian([-0.3, 0.2, -0.4], 0.25, 0.8)],
                                [-1, -1, -1], [1, 1, 1])


GEOMETRY = d2vr.uniform_geometry(24, 48, 24, 1.0, -1.0, 1.0)


@pytest.fixture(scope="module")
def scan():
    return d2vr.scan(blobs(), GEOMETRY, 48, 24)


def settings(mode, pre=False):
    return d2vr.RenderSettings(mode=mode, iso_value=0.5, early_termination=1.0, preintegrated=pre,
                               transfer=d2vr.TransferFunction(0.0, 1.2, 6.0), background=(0.1, 0.2, 0.3, 1.0))


def unsplit(scan, cam, s):
    rgba, depth, _ = d2vr.render(d2vr.ProjectionField(scan), cam, s, return_depth=True)
    return rgba, depth


def compare(ref, got):
    (ra, rd), (ga, gd) = ref, got
    assert ra.shape == ga.shape
    err = float(np.max(np.abs(ra - ga)))
    if rd is not None:
        hit = np.isfinite(rd)
        assert np.array_equal(hit, np.isfinite(gd))
        assert hit.any()
        err = max(err, float(np.max(np.abs(rd[hit] - gd[hit]))))
    return err


CASES = [("iso", False), ("dvr", False), ("dvr", True), ("mip", False), ("drr", False)]


def frame(field, kind):
    lo, hi = field.bounds
    return d2vr.Camera.frame_box(lo, hi, 0.7, 0.5, 24, 20, kind)


@pytest.mark.parametrize("kind", ["orthographic", "perspective"])
@pytest.mark.parametrize("mode,pre", CASES)
def test_slabs_in_one_process_equal_the_unsplit_render(scan, kind, mode, pre):
    cam = frame(d2vr.ProjectionField(scan), kind)
    s = settings(mode, pre)
    ref = unsplit(scan, cam, s)
    for n in (1, 3):
        assert compare(ref, dd.render(scan, cam, s, slabs=n)) <= TOL, (mode, pre, kind, n)


@pytest.fixture(scope="module")
def cone_scan():
    return d2vr.scan(blobs(), d2vr.uniform_cone_geometry(36, 24, 24, 1.0, 1.0, 0.15), 24, 24)


def test_cone_beam_slabs_equal_the_unsplit_render(cone_scan):
    cam = frame(d2vr.ProjectionField(cone_scan), "perspective")
    for mode, pre in CASES:
        s = settings(mode, pre)
        assert compare(unsplit(cone_scan, cam, s), dd.render(cone_scan, cam, s, slabs=3)) <= TOL, (mode, pre)
    sub = d2vr.slab_subset(cone_scan, 4, 20)  # a vector geometry: it travels to workers
    back = pickle.loads(pickle.dumps(sub))
    assert back.beam == "cone" and np.array_equal(back.data, sub.data)
    np.testing.assert_array_equal(back.cone_views, sub.cone_views)


def test_phantom_source_scans_only_its_rows_and_equals_the_whole_scan(scan):
    cam = frame(d2vr.ProjectionField(scan), "perspective")
    src = dd.PhantomSource(blobs, GEOMETRY, 48, 24)
    first, end = src.rows(-0.3, 0.25, 0.0, d2vr.SLAB_APRON_ROWS)
    assert (first, end) == d2vr.slab_rows(scan, -0.3, 0.25)
    sub = src.make_slab(src.slab_task_input(first, end))
    assert sub.rows == end - first < scan.rows
    np.testing.assert_allclose(sub.data, scan.data[:, first:end], rtol=0, atol=1e-6)
    s = settings("dvr", True)
    assert compare(unsplit(scan, cam, s), dd.render(src, cam, s, slabs=3)) <= TOL


@pytest.mark.parametrize("fmt", ["raw", "hdf5", "multipage-tiff", "folder"])
def test_file_source_reads_only_each_slabs_rows(scan, tmp_path, fmt):
    path = d2vr.save_projection_set(scan, tmp_path / fmt, format=fmt)
    src = dd.FileSource(path)
    sub, rep = d2vr.load_projection_set(path, crop_rows=(10, 30), center_of_rotation_px=src.center_raw_px)
    crop = next(st for st in rep["stages"] if st["name"] == "crop")
    assert "rows [10, 30) x cols [0, 24) of 48 x 24 (only these rows read)" in crop["summary"], crop
    np.testing.assert_array_equal(sub.data, scan.data[:, 10:30])
    cam = frame(d2vr.ProjectionField(scan), "perspective")
    s = settings("iso")
    assert compare(unsplit(scan, cam, s), dd.render(src, cam, s, slabs=3)) <= TOL


def test_auto_slabs_fit_the_budget(scan):
    src = dd.SetSource(scan)
    step = 1.0 / 48
    whole = dd.slab_bytes(src.shape(), 48)
    assert dd.auto_slabs(src, step, budget_bytes=2 * whole) == 1
    n = dd.auto_slabs(src, step, budget_bytes=whole / 2)
    assert n > 1
    rows = max(e - f for (_, _, _, f, e) in dd.plan_slabs(src, n, step))
    assert dd.slab_bytes(src.shape(), rows) <= 0.8 * whole / 2
    with pytest.raises(d2vr.InvalidArgument):
        dd.render(scan, d2vr.Camera(), settings("mip"), slabs=0)


def test_partial_images_and_task_arguments_pickle(scan):
    f = d2vr.ProjectionField(scan)
    cam = frame(f, "perspective")
    s = settings("dvr")
    p = d2vr.render_partial(f, cam, s, d2vr.ViewDomain.of(scan))
    q = pickle.loads(pickle.dumps(p))
    assert q.mode == "dvr" and np.array_equal(q.rgba, p.rgba) and np.array_equal(q.depth, p.depth)
    d = pickle.loads(pickle.dumps(d2vr.ViewDomain.of(scan)))
    assert d.clip_ray((0, -5, 0.1), (0, 1, 0)) == d2vr.ViewDomain.of(scan).clip_ray((0, -5, 0.1), (0, 1, 0))
    c2 = pickle.loads(pickle.dumps(cam))
    s2 = pickle.loads(pickle.dumps(s))
    assert np.array_equal(d2vr.render(f, c2, s2)[0], d2vr.render(f, cam, s)[0])
    sub = pickle.loads(pickle.dumps(d2vr.slab_subset(scan, 4, 20)))
    assert np.array_equal(sub.data, scan.data[:, 4:20])


def test_a_pixel_stride_is_refused_before_any_slab_task(scan):
    s = d2vr.RenderSettings(mode="mip")
    s.pixel_stride = 2
    field = d2vr.ProjectionField(scan)
    with pytest.raises(d2vr.InvalidArgument, match="render_frames: RenderSettings.pixel_stride is 2"):
        dd.render(scan, frame(field, "perspective"), s, slabs=2)


def test_composite_refuses_mismatched_partials(scan):
    a = d2vr.PartialImage("dvr", 2, 2, np.zeros(16), np.zeros(4))
    b = d2vr.PartialImage("mip", 2, 2, np.zeros(16), np.zeros(4))
    with pytest.raises(d2vr.InvalidArgument):
        d2vr.composite(a, b)
    with pytest.raises(d2vr.ShapeError):
        d2vr.PartialImage("dvr", 2, 2, np.zeros(15), np.zeros(4))


# ---- Dask distributed on loopback

distributed = pytest.importorskip("distributed")
pytestmark = pytest.mark.filterwarnings("ignore:make_current is deprecated:DeprecationWarning")


@pytest.fixture(scope="module")
def client():
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                       dashboard_address=None, silence_logs=40)
    c = distributed.Client(cluster)
    yield c
    c.close()
    cluster.close()


@pytest.mark.parametrize("mode,pre", [("iso", False), ("dvr", True), ("drr", False)])
def test_local_cluster_equals_the_unsplit_render(scan, client, mode, pre):
    cam = frame(d2vr.ProjectionField(scan), "perspective")
    s = settings(mode, pre)
    assert compare(unsplit(scan, cam, s), dd.render(scan, cam, s, client=client, slabs=4)) <= TOL


def test_local_cluster_cone_beam(cone_scan, client):
    cam = frame(d2vr.ProjectionField(cone_scan), "orthographic")
    s = settings("iso")
    assert compare(unsplit(cone_scan, cam, s), dd.render(cone_scan, cam, s, client=client, slabs=3)) <= TOL


def test_local_cluster_with_sources_that_make_their_own_rows(scan, client, tmp_path):
    import functools
    cam = frame(d2vr.ProjectionField(scan), "orthographic")
    s = settings("mip")
    ref = unsplit(scan, cam, s)
    blobs_ = [((0.2, 0.0, 0.1), 0.3, 1.0), ((-0.3, 0.2, -0.4), 0.25, 0.8)]
    phantom = dd.PhantomSource(functools.partial(dd.gaussian_phantom, blobs_, (-1, -1, -1), (1, 1, 1)), GEOMETRY, 48, 24)
    files = dd.FileSource(d2vr.save_projection_set(scan, tmp_path / "h5", format="hdf5"))
    for src in (phantom, files):
        assert compare(ref, dd.render(src, cam, s, client=client, slabs=3)) <= TOL


def test_frames_of_an_animation_share_each_slabs_field(scan, client):
    lo, hi = d2vr.ProjectionField(scan).bounds
    cams = [d2vr.Camera.frame_box(lo, hi, a, 0.4, 16, 16, "perspective") for a in (0.0, 1.0, 2.0)]
    s = settings("iso")
    got = dd.render_frames(scan, cams, s, client=client, slabs=3)
    assert len(got) == 3
    for cam, img in zip(cams, got):
        assert compare(unsplit(scan, cam, s), img) <= TOL
    assert not np.array_equal(got[0][0], got[1][0])


def test_tasks_use_their_workers_threads(client):
    def threads_in_task():
        dd._cap_threads_to_worker()
        return d2vr.max_threads()
    assert client.submit(threads_in_task, pure=False).result() == 1  # threads_per_worker=1


def test_a_source_that_disappears_is_a_clear_error_on_the_client(scan, client, tmp_path):
    import shutil
    src = dd.FileSource(d2vr.save_projection_set(scan, tmp_path / "gone", format="hdf5"))
    shutil.rmtree(tmp_path / "gone")
    cam = frame(d2vr.ProjectionField(scan), "perspective")
    with pytest.raises(d2vr.IoError, match="gone/manifest.json"):
        dd.render(src, cam, settings("mip"), client=client, slabs=2, retries=0)


def test_a_worker_killed_mid_render_changes_nothing(scan, client):
    import os
    import signal
    import threading
    import time

    cam = frame(d2vr.ProjectionField(scan), "perspective")
    s = settings("dvr")
    s.step_mm = 0.002  # slow enough tasks that the kill lands mid-render
    ref = dd.render(scan, cam, s, slabs=6)
    pids = client.run(os.getpid)
    victim = next(iter(pids.values()))
    killed = threading.Event()

    def kill_when_busy():
        deadline = time.time() + 30
        while time.time() < deadline:
            busy = client.processing()
            if any(busy.values()):
                os.kill(victim, signal.SIGKILL)
                killed.set()
                return
            time.sleep(0.01)

    t = threading.Thread(target=kill_when_busy)
    t.start()
    got = dd.render(scan, cam, s, client=client, slabs=6)
    t.join()
    assert killed.is_set()
    assert np.array_equal(ref[0], got[0])
    client.wait_for_workers(2, timeout=60)  # the nanny restarts the worker


@pytest.mark.parametrize("fmt", ["raw", "hdf5", "multipage-tiff"])
def test_row_reads_of_flipped_images_are_the_flipped_images_rows(tmp_path, fmt):
    import json
    s = d2vr.scan(blobs(), d2vr.uniform_geometry(6, 20, 12, 1.0, -1.0, 1.0), 20, 12)
    path = d2vr.save_projection_set(s, tmp_path / fmt, format=fmt)
    m = json.load(open(path))
    m["images"]["flip"] = ["rows"]
    with open(path, "w") as f:
        json.dump(m, f)
    full, _ = d2vr.load_projection_set(path, center_of_rotation_px=5.5)
    part, rep = d2vr.load_projection_set(path, crop_rows=(3, 11), center_of_rotation_px=5.5)
    crop = next(st["summary"] for st in rep["stages"] if st["name"] == "crop")
    assert "rows [9, 17)" in crop and "only these rows read" in crop  # stored rows [3, 11), flipped
    np.testing.assert_array_equal(part.data, full.data[:, 9:17])


def test_grid_reconstruction_in_slabs_equals_the_whole_fields_and_exports_one_grid(scan, client, tmp_path):
    lo, hi = (-0.7, -0.7, -0.9), (0.7, 0.7, 0.9)
    ref = np.asarray(d2vr.GridField.reconstruct(d2vr.ProjectionField(scan), (20, 20, 18), lo, hi).data)
    for c in (None, client):
        vol = dd.reconstruct(scan, (20, 20, 18), lo, hi, client=c, slabs=4)
        assert vol.shape == (18, 20, 20)
        assert np.nanmax(np.abs(vol - ref)) <= TOL * np.nanmax(np.abs(ref))
    path = tmp_path / "density.vdb"
    d2vr.export_vdb(vol, path, lo=lo, hi=hi)
    back = np.asarray(d2vr.read_vdb_grid(path)["data_zyx"])
    assert back.shape == vol.shape  # every voxel active (no zeros: all inside the covered circle)
    np.testing.assert_allclose(back, vol, rtol=0, atol=1e-6)


def test_pickled_classes_list_every_settable_member():
    # A member added to RenderSettings, Camera or Shading must travel to the workers too.
    deprecated = {"ambient", "diffuse", "specular", "shininess", "light_camera"}  # RenderSettings' old aliases
    for cls, names in ((d2vr.RenderSettings, dd._SETTINGS), (d2vr.Camera, dd._CAMERA), (d2vr.Shading, dd._SHADING)):
        settable = {k for k, v in vars(cls).items() if isinstance(v, property) and v.fset is not None}
        if cls is d2vr.RenderSettings:
            settable -= deprecated
        assert settable == set(names), (cls.__name__, settable ^ set(names))
