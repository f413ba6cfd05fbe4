# SPDX-License-Identifier: GPL-3.0-or-later
"""Durable writes from Python: under a file-size limit (RLIMIT_FSIZE, what a full disk looks like to
write(2)) write_image, export_vdb and save_projection_set raise d2vr.IoError (an OSError) with the
OS reason, leave an existing good target byte-identical and leave no temporary behind. The limit
is set in a subprocess, so this test process keeps its own."""
import json
import os
import subprocess
import sys
import textwrap

import pytest

import d2vr  # noqa: F401 - fails early here if the module is not importable

CHILD = textwrap.dedent(r'''
    import json, math, os, resource, signal, sys
    import numpy as np
    import d2vr

    out = sys.argv[1]
    rng = np.random.default_rng(5)
    small, big = rng.random((4, 4, 4), np.float32), rng.random((128, 128, 4), np.float32)
    vsmall, vbig = rng.random((8, 8, 8), np.float32), rng.random((32, 32, 32), np.float32)

    def noise_set(views, rows, cols):  # noise: no format compresses a view below the limit
        geom = d2vr.uniform_geometry(views, rows, cols, 1.0, -0.2, 0.2)
        return d2vr.ProjectionSet(rng.random((views, rows, cols), np.float32), geom)

    s_small, s_big = noise_set(3, 2, 8), noise_set(4, 32, 256)  # 32 KiB per view: above the limit

    def tree(p):
        if os.path.isfile(p):
            return {"": open(p, "rb").read().hex()}
        return {os.path.relpath(os.path.join(d, f), p): open(os.path.join(d, f), "rb").read().hex()
                for d, _, fs in os.walk(p) for f in fs}

    cases = []
    for name, bits in (("a.png", 8), ("a.exr", 32), ("a.tif", 16)):
        p = os.path.join(out, name)
        d2vr.write_image(p, small, bits=bits)
        cases.append((name, p, lambda p=p, bits=bits: d2vr.write_image(p, big, bits=bits)))
    p = os.path.join(out, "g.vdb")
    d2vr.export_vdb(vsmall, p, lo=(0, 0, 0), hi=(1, 1, 1))
    cases.append(("g.vdb", p, lambda p=p: d2vr.export_vdb(vbig, p, lo=(0, 0, 0), hi=(1, 1, 1))))
    for fmt in ("folder", "multipage-tiff", "raw", "hdf5"):
        p = os.path.join(out, "scan-" + fmt)
        d2vr.save_projection_set(s_small, p, format=fmt)
        cases.append((fmt, p, lambda p=p, fmt=fmt: d2vr.save_projection_set(s_big, p, format=fmt, overwrite=True)))

    p = os.path.join(out, "stats.json")
    d2vr.write_text(p, "{}")
    cases.append(("stats.json", p, lambda p=p: d2vr.write_text(p, "x" * (64 * 1024))))

    good = {name: tree(p) for name, p, _ in cases}
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (16 * 1024, hard))
    results = {}
    for name, p, write in cases:
        try:
            write()
            results[name] = {"raised": None}
        except Exception as e:  # noqa: BLE001 - the type is what is checked
            results[name] = {"raised": type(e).__name__, "oserror": isinstance(e, OSError), "message": str(e)}
    resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
    for name, p, _ in cases:
        results[name]["unchanged"] = tree(p) == good[name]
    results["temporaries"] = [f for f in os.listdir(out) if "d2vr-tmp" in f or ".tmp-" in f]
    print(json.dumps(results))
''')


def test_writes_under_a_file_size_limit_raise_and_keep_the_old_target(tmp_path):
    proc = subprocess.run([sys.executable, "-c", CHILD, str(tmp_path)], capture_output=True, text=True, timeout=120,
                          env=dict(os.environ))
    assert proc.returncode == 0, proc.stderr
    results = json.loads(proc.stdout.strip().splitlines()[-1])
    assert results.pop("temporaries") == []
    assert len(results) == 9  # 3 images, a VDB, 4 set formats, a text file (render statistics)
    for name, r in results.items():
        assert r["raised"] == "IoError" and r["oserror"], (name, r)
        assert "File too large" in r["message"], (name, r["message"])
        assert "\n" not in r["message"]
        assert r["unchanged"], name


def test_write_text_replaces_whole_and_image_bits_follow_the_native_rules(tmp_path):
    p = tmp_path / "stats.json"
    d2vr.write_text(str(p), "old")
    d2vr.write_text(p, '{"a": 1}')
    assert p.read_text() == '{"a": 1}' and [f.name for f in tmp_path.iterdir()] == ["stats.json"]
    with pytest.raises(d2vr.IoError, match="write_text"):
        d2vr.write_text(str(tmp_path / "missing" / "x.json"), "x")
    # One rule for bit depths (native image_io.cpp), used by write_image and the CLIs alike.
    assert [d2vr.image_bits(n) for n in ("a.png", "a.tif", "a.exr")] == [8, 8, 32]
    assert d2vr.image_bits("a.exr", 16) == 16 and d2vr.image_bits("a.TIFF", 32) == 32
    for name, bits in (("a.png", 32), ("a.exr", 8), ("a.tif", 12)):
        with pytest.raises(d2vr.InvalidArgument, match=f"bits {bits} not supported"):
            d2vr.image_bits(name, bits)
    with pytest.raises(d2vr.InvalidArgument, match="unsupported extension"):
        d2vr.image_bits("a.jpg")
