# SPDX-License-Identifier: GPL-3.0-or-later
"""Small helpers for command-line rendering (samples/render.py, the demo, the add-on's headless
path): a text progress bar, a default transfer function for a value range, scene construction
from a phantom or a projection set on disk, and PNG normalisation of MIP/DRR images."""
from __future__ import annotations

import json
import os
import sys
import time
from typing import Callable, Optional

import numpy as np

from . import _native as _d


class ProgressBar:
    """A one-line text progress bar on a stream (stderr by default): ``bar(fraction)``.

    Usable as a d2vr progress callback (returns True = go on). Redraws at most every 50 ms."""

    def __init__(self, label: str, stream=None, width: int = 30):
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        self.start = time.perf_counter()
        self._last = -1.0
        self._last_draw = 0.0

    def __call__(self, fraction: float) -> bool:
        now = time.perf_counter()
        if fraction < 1.0 and now - self._last_draw < 0.05 and fraction - self._last < 0.1:
            return True
        self._last, self._last_draw = fraction, now
        filled = int(round(self.width * max(0.0, min(1.0, fraction))))
        bar = "#" * filled + "-" * (self.width - filled)
        self.stream.write(f"\r{self.label:<18} [{bar}] {100 * fraction:5.1f}% {now - self.start:6.1f} s")
        if fraction >= 1.0:
            self.stream.write("\n")
        self.stream.flush()
        return True

    def done(self) -> None:
        if self._last < 1.0:
            self(1.0)


def default_transfer(vmin: float, vmax: float, sigma_max: float, threshold: float = 0.4) -> "_d.TransferFunction":
    """Transparent below vmin + threshold (vmax - vmin), then warm colours rising to white and an
    extinction rising to ``sigma_max`` (1/mm) at 60 % of the window."""
    w = vmax - vmin
    return _d.TransferFunction.from_points(
        [(vmin, 0, 0, 0, 0),
         (vmin + threshold * w, 0.8, 0.3, 0.1, 0),
         (vmin + 0.5 * w, 1.0, 0.7, 0.3, 0.4 * sigma_max),
         (vmin + 0.6 * w, 1.0, 1.0, 1.0, sigma_max),
         (vmax, 1.0, 1.0, 1.0, sigma_max)],
        256, "extinction", 1.0, vmin, vmax)


def default_sigma(bounds) -> float:
    """The DVR peak extinction (1/mm) for a field's box: 20 over its smallest extent, so a ray across
    the thinnest side reaches optical depth 20 at the top of the window. (The largest extent made a
    one-row set, a slab one row thick, all but transparent: optical depth ~0.2 through the slab.)"""
    lo, hi = bounds
    extent = min(b - a for a, b in zip(lo, hi))
    return 20.0 / extent if extent > 0 else 1.0


def value_range(field, n: int = 20000, seed: int = 1, percentiles=(0.5, 99.5)) -> tuple[float, float]:
    """Robust value range of a field: percentiles of its values at random points of its box."""
    lo, hi = field.bounds
    rng = np.random.default_rng(seed)
    pts = (np.asarray(lo) + rng.random((n, 3)) * (np.asarray(hi) - np.asarray(lo))).astype(np.float32)
    v = field.values(pts)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return 0.0, 1.0
    a, b = np.percentile(v, percentiles)
    if not b > a:
        b = a + 1.0
    return float(a), float(b)


def load_set(path: str, progress: Optional[Callable[[float], bool]] = None):
    """A ProjectionSet from a manifest, a folder (with manifest.json, or a layout the loader
    recognises, e.g. Savu's) or an HDF5 file: d2vr.load_projection_set decides, relative paths
    against the current folder. Raises RuntimeError if this build has no loader yet."""
    if not hasattr(_d, "load_projection_set"):
        raise RuntimeError("--set: loading projection sets is not available yet in this build "
                           "(d2vr.load_projection_set is missing)")
    result = _d.load_projection_set(path)
    return result[0] if isinstance(result, tuple) else result


def phantom_set(name: str, views: int, detector: int, progress=None, margin: float = 1.1):
    """Scan a phantom ('ml' or 'shepp-logan', both in the unit cube) with `views` views of
    detector x detector pixels covering [-margin, margin] mm across and along z. The margin puts the
    phantom's edges (Marschner-Lobb's cylinder wall at r = 1) inside the field's domain, so they can
    show as surfaces; with margin 1 they would coincide with the domain boundary."""
    if name in ("ml", "marschner-lobb"):
        phantom = _d.MarschnerLobb()
    elif name in ("shepp-logan", "shepp_logan", "sl"):
        phantom = _d.shepp_logan()
    else:
        raise ValueError(f"--phantom: unknown phantom '{name}'; expected one of ml, shepp-logan")
    geom = _d.uniform_geometry(views, detector, detector, margin, -margin, margin)
    return phantom, _d.scan(phantom, geom, detector, detector, progress=progress)


def to_display(rgba: np.ndarray, mode: str) -> np.ndarray:
    """MIP/DRR images carry raw values in rgb: map them to [0, 1] over the image's own range for
    an 8/16-bit file (alpha untouched). Other modes are returned as they are."""
    if mode not in ("mip", "drr"):
        return rgba
    out = rgba.copy()
    hit = out[..., 3] > 0
    if hit.any():
        v = out[..., 0][hit]
        lo, hi = float(v.min()), float(v.max())
        scale = 1.0 / (hi - lo) if hi > lo else 1.0
        for c in range(3):
            out[..., c] = np.where(hit, (out[..., c] - lo) * scale, 0.0)
    return out


IMAGE_EXTENSIONS = (".png", ".exr", ".tif", ".tiff")


def check_output_path(path: str, option: str, extensions: Optional[tuple] = None) -> str:
    """Checks, before any work, that ``path`` can be written: not a folder, its nearest existing
    ancestor a writable folder (missing folders are made when writing), and, given ``extensions``,
    one of them. Returns the absolute path; raises d2vr.IoError naming ``option``."""
    out = os.path.abspath(os.fsdecode(path))
    if os.path.isdir(out):
        raise _d.IoError(f"{option}: '{out}' is a folder; expected a file path")
    if extensions is not None and not out.lower().endswith(extensions):
        raise _d.IoError(f"{option}: '{out}' has an unsupported extension; expected one of "
                         f"{', '.join(extensions)}")
    parent = os.path.dirname(out)
    while not os.path.exists(parent):
        parent = os.path.dirname(parent)
    if not os.path.isdir(parent):
        raise _d.IoError(f"{option}: '{parent}' is not a folder; expected a folder to write '{out}' in")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise _d.IoError(f"{option}: folder '{parent}' is not writable")
    return out


def check_image_bits(path: str, bits: Optional[int]) -> int:
    """The bit depth for ``path`` (default 8 for PNG/TIFF, 32 for EXR); raises d2vr.InvalidArgument
    for one the format cannot store, before any work."""
    try:
        return _d.image_bits(path, bits or 0)  # the formats' rules live in native/src/image_io.cpp
    except _d.InvalidArgument as e:
        raise _d.InvalidArgument(f"--bits: {e}") from None


def check_render_outputs(out: str, bits: Optional[int], stats_json: Optional[str] = None) -> tuple:
    """A render CLI's outputs, checked before any work (a bad one must not cost a render): the
    image path and its bit depth, and the statistics JSON if given. Returns (out, bits)."""
    out = check_output_path(out, "--out", IMAGE_EXTENSIONS)
    bits = check_image_bits(out, bits)
    if stats_json:
        check_output_path(stats_json, "--stats-json")
    return out, bits


def write_text(path: str, text: str) -> None:
    """Writes ``text`` to ``path`` complete or not at all (d2vr.write_text), making missing
    folders (checked by check_output_path)."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    _d.write_text(path, text)


def run_main(prog: str, main: Callable[[], int]) -> int:
    """Runs a command-line ``main``: a user error (d2vr.Error other than InternalError, OSError)
    prints one line "<prog>: <message>" to stderr and gives exit status 2; Ctrl-C gives 130. Bugs
    (d2vr.InternalError, anything else) keep their traceback."""
    try:
        return main()
    except _d.InternalError:
        raise
    except (_d.Error, OSError) as e:
        print(f"{prog}: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130


def stats_json(stats: dict, wall_s: float, extra: Optional[dict] = None) -> str:
    """RenderStats plus wall time as JSON text."""
    d = dict(stats)
    d["wall_seconds"] = wall_s
    if extra:
        d.update(extra)
    return json.dumps(d, indent=2, sort_keys=True)
