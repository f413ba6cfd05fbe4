# SPDX-License-Identifier: GPL-3.0-or-later
"""scripts/bpy_env.py: the bpy venvs are made from the pinned, cached wheels, and a rerun with the
same pins downloads and installs nothing (no network, no pip)."""
from __future__ import annotations

import pytest


@pytest.fixture
def bpy_env(load_script):
    return load_script("scripts/bpy_env.py")


def test_every_series_pins_a_cpython_311_bpy_and_all_its_requirements(bpy_env):
    assert set(bpy_env.BPY_VERSIONS) == {"4.5", "5.0"}
    for series, version in bpy_env.BPY_VERSIONS.items():
        assert version.startswith(series + ".")
        pins = bpy_env.pins_for(series)
        assert all(p.count("==") == 1 for p in pins), pins
        names = {p.split("==")[0] for p in pins}
        assert {"bpy", "numpy", "cython", "requests", "zstandard", "pytest"} <= names
    assert bpy_env.BPY_PYTHON == (3, 11)


def test_cached_wheel_matches_normalised_names_and_exact_versions(bpy_env, tmp_path):
    for f in ("charset_normalizer-3.5.3-cp311-cp311-manylinux_2_28_x86_64.whl", "bpy-4.5.18-cp311-cp311-x.whl",
              "bpy-4.5.1-cp311-cp311-x.whl"):
        (tmp_path / f).write_bytes(b"")
    assert bpy_env.cached_wheel(str(tmp_path), "charset-normalizer==3.5.3").endswith("charset_normalizer-3.5.3-cp311"
                                                                                     "-cp311-manylinux_2_28_x86_64.whl")
    assert bpy_env.cached_wheel(str(tmp_path), "bpy==4.5.18").endswith("bpy-4.5.18-cp311-cp311-x.whl")
    assert bpy_env.cached_wheel(str(tmp_path), "bpy==4.5.17") is None


def test_ensure_downloads_only_missing_wheels_and_reruns_do_nothing(bpy_env, tmp_path, monkeypatch):
    calls = []
    build = tmp_path / "build"
    wheels = build / "bpy" / "wheels"
    wheels.mkdir(parents=True)
    pins = bpy_env.pins_for("4.5")
    for p in pins[1:]:  # everything but bpy already cached
        name, version = p.split("==")
        (wheels / f"{name.replace('-', '_')}-{version}-py3-none-any.whl").write_bytes(b"")

    def run(cmd, check):
        calls.append(cmd)
        if "download" in cmd:
            (wheels / "bpy-4.5.18-cp311-cp311-manylinux_2_28_x86_64.whl").write_bytes(b"")
        if "venv" in cmd:
            py = build / "bpy" / "venv-4.5" / "bin" / "python"
            py.parent.mkdir(parents=True)
            py.write_text("")

    monkeypatch.setattr(bpy_env.subprocess, "run", run)
    py = bpy_env.ensure(str(build), "4.5")
    assert py == str(build / "bpy" / "venv-4.5" / "bin" / "python")
    download, venv, install = calls
    assert download[-1:] == ["bpy==4.5.18"] and "--no-deps" in download
    assert venv[1:3] == ["-m", "venv"]
    assert "--no-index" in install and len([a for a in install if a.endswith(".whl")]) == len(pins)
    calls.clear()
    assert bpy_env.ensure(str(build), "4.5") == py
    assert calls == []  # pins unchanged: nothing downloaded, nothing installed
