#!/usr/bin/env python3
# SPDX-License-Identifier: GPL-3.0-or-later
"""Prepares the OpenImageIO the self-contained wheel links: the OIIO project's own wheel.

Debian's libOpenImageIO links 260 libraries (ffmpeg, OpenCV, GDAL, ...); the package index's
``openimageio`` wheel, built by the OpenImageIO project, carries a libOpenImageIO whose image
libraries (TIFF, PNG, OpenEXR, ...) are linked in statically: it needs only zlib and glibc. The
wheel has no headers, so they come from the same release's source archive. Both downloads are
pinned by sha256 and cached, so a rerun downloads nothing.

  oiio_sdk.py DEST     -> DEST/include/OpenImageIO/*.h (oiioversion.h configured, fmt bundled)
                          DEST/lib/libOpenImageIO.so.X, libOpenImageIO_Util.so.X
                          DEST/sdk.cmake (read by cmake/OpenImageIOFromSdk.cmake)
"""
from __future__ import annotations

import argparse
import hashlib
import os
import re
import shutil
import sys
import tarfile
import tempfile
import urllib.request
import zipfile

VERSION = "3.0.21.0"  # OpenImageIO 3.0.21 (the newest 3.0 release; 3.0 is the ABI Blender 4.5 uses)
_FILES = "https://files.pythonhosted.org/packages"
WHEEL = (
    f"{_FILES}/f8/1e/080c1f5b2a05a50f2c81a0813575806d341758a6a87829902aed6be38ac8/"
    f"openimageio-{VERSION}-cp311-cp311-manylinux_2_27_x86_64.manylinux_2_28_x86_64.whl",
    "26e9183ec3538481b3bf194c6614a79cc19021c80472e10c2f003cd928aca70d",
)
SDIST = (
    f"{_FILES}/2d/65/654abf0489fa744f97d2da71e0e7948f50b26e5c92592430a2016db493b9/"
    f"openimageio-{VERSION}.tar.gz",
    "404540688f14a770de37fc545aa7d17bec222e4bd44aefe39b0f6393eafcf086",
)
# What the wheel's libOpenImageIO was built with (`oiiotool --buildinfo`); the version header says so.
BUILD_CXX_STANDARD = 17
IMATH_VERSION = (3, 1)
CMAKE_DEFINES = {"OIIO_TBB": 0}  # "TBB NONE" in its build info
FMT_HEADERS = "/usr/include/fmt"  # Debian's libfmt-dev (header-only use, as OIIO's own build does)


def _sha256(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _digest_self() -> str:
    """Changes when this script does, so an SDK prepared by an older version is remade."""
    return _sha256(os.path.abspath(__file__))[:12]


def fetch(url: str, sha256: str, cache: str) -> str:
    """The cached file for url, downloaded (and checked) only when missing or corrupt."""
    os.makedirs(cache, exist_ok=True)
    path = os.path.join(cache, url.rsplit("/", 1)[1])
    if os.path.isfile(path) and _sha256(path) == sha256:
        return path
    print(f"oiio_sdk: downloading {url}", flush=True)
    fd, tmp = tempfile.mkstemp(dir=cache, prefix=".download-")
    try:
        with os.fdopen(fd, "wb") as out, urllib.request.urlopen(url, timeout=120) as r:
            shutil.copyfileobj(r, out)
            out.flush()
            os.fsync(out.fileno())
        got = _sha256(tmp)
        if got != sha256:
            raise SystemExit(f"oiio_sdk: {url}: sha256 {got}, expected {sha256}")
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return path


def _version_header(template: str) -> str:
    major, minor, patch, tweak = (int(x) for x in VERSION.split("."))
    values = {
        "PROJECT_VERSION_MAJOR": major, "PROJECT_VERSION_MINOR": minor,
        "PROJECT_VERSION_PATCH": patch, "PROJECT_VERSION_TWEAK": tweak,
        "PROJECT_VERSION_RELEASE_TYPE": "", "PROJ_NAME": "OIIO",
        "PROJ_NAMESPACE_V": f"OpenImageIO_v{major}_{minor}",
        "Imath_VERSION_MAJOR": IMATH_VERSION[0], "Imath_VERSION_MINOR": IMATH_VERSION[1],
        "CMAKE_CXX_STANDARD": BUILD_CXX_STANDARD,
    }
    for key, value in values.items():
        template = template.replace(f"@{key}@", str(value))
    for key, value in CMAKE_DEFINES.items():
        template = template.replace(f"#cmakedefine01 {key}", f"#define {key} {value}")
    if "#cmakedefine" in template:
        raise SystemExit("oiio_sdk: oiioversion.h.in has a #cmakedefine this script does not know")
    leftover = sorted(set(re.findall(r"@[A-Za-z_]+@", template)))
    if leftover:
        raise SystemExit(f"oiio_sdk: oiioversion.h.in has unknown variables {leftover}")
    return template


def build(dest: str, cache: str) -> None:
    stamp = os.path.join(dest, "sdk.cmake")
    if os.path.isfile(stamp):
        with open(stamp) as f:
            if f"# {VERSION} {_digest_self()}\n" in f.read():
                return
    wheel = fetch(*WHEEL, cache)
    sdist = fetch(*SDIST, cache)
    tmp = tempfile.mkdtemp(dir=os.path.dirname(os.path.abspath(dest)) or ".", prefix=".oiio-sdk-")
    try:
        inc = os.path.join(tmp, "include", "OpenImageIO")
        prefix = f"openimageio-{VERSION}/src/include/OpenImageIO/"
        with tarfile.open(sdist) as tf:
            for m in tf.getmembers():
                if m.isfile() and m.name.startswith(prefix) and ".." not in m.name:
                    rel = m.name[len(prefix):]
                    out = os.path.join(inc, rel)
                    os.makedirs(os.path.dirname(out), exist_ok=True)
                    with tf.extractfile(m) as src, open(out, "wb") as dst:
                        shutil.copyfileobj(src, dst)
        template = os.path.join(inc, "oiioversion.h.in")
        with open(template) as f:
            header = _version_header(f.read())
        with open(os.path.join(inc, "oiioversion.h"), "w") as f:
            f.write(header)
        os.remove(template)
        fmt_dir = os.path.join(inc, "detail", "fmt")
        os.makedirs(fmt_dir, exist_ok=True)
        for name in ("core.h", "format.h", "format-inl.h", "ostream.h", "printf.h"):
            shutil.copy(os.path.join(FMT_HEADERS, name), fmt_dir)
        libdir = os.path.join(tmp, "lib")
        os.makedirs(libdir)
        libs = []
        with zipfile.ZipFile(wheel) as zf:
            for name in zf.namelist():
                base = os.path.basename(name)
                if name.startswith("OpenImageIO/lib/") and base.startswith("libOpenImageIO"):
                    with zf.open(name) as src, open(os.path.join(libdir, base), "wb") as dst:
                        shutil.copyfileobj(src, dst)
                    libs.append(base)
        main = [n for n in libs if n.startswith("libOpenImageIO.so")]
        util = [n for n in libs if n.startswith("libOpenImageIO_Util.so")]
        if len(main) != 1 or len(util) != 1:
            raise SystemExit(f"oiio_sdk: {wheel}: expected one libOpenImageIO and one _Util, got {libs}")
        with open(os.path.join(tmp, "sdk.cmake"), "w") as f:
            f.write(f"# {VERSION} {_digest_self()}\n"
                    f'set(D2VR_OIIO_SDK_VERSION "{VERSION}")\n'
                    f'set(D2VR_OIIO_SDK_LIB "lib/{main[0]}")\n'
                    f'set(D2VR_OIIO_SDK_UTIL_LIB "lib/{util[0]}")\n')
        if os.path.exists(dest):
            shutil.rmtree(dest)
        os.replace(tmp, dest)
    finally:
        if os.path.exists(tmp):
            shutil.rmtree(tmp)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dest", help="SDK folder to create (e.g. build/wheel/oiio-sdk)")
    ap.add_argument("--cache", help="download cache (default: DEST/../downloads)")
    a = ap.parse_args(argv)
    dest = os.path.abspath(a.dest)
    build(dest, a.cache or os.path.join(os.path.dirname(dest), "downloads"))
    print(dest)
    return 0


if __name__ == "__main__":
    sys.exit(main())
