#!/usr/bin/env python3
# SPDX-License-Identifier: GPL-3.0-or-later
"""`make demo`: everything a new user should see, written into one folder (default out/).

Steps (each a script a user can also run alone; a step whose script is absent is skipped):
  1. samples/table1.py           the seed's Table 1 row (grid DVR vs D2VR data error)
  2. samples/render.py           Marschner-Lobb iso and DVR, D2VR beside grid DVR (PNG)
     samples/preintegration.py   a thin-shell TF: slab artefacts, and pre-integration removing them
     samples/cranium.py          Debian's Cranium CT volume scanned, rendered as truth/D2VR/grid
  3. samples/report.py           error against run time (CSV, JSON, PNG plots, Markdown)
  4. samples/blender_demo.py     headless Blender: import, render D2VR and grid DVR (Cycles)
The real data in ../shared/data is used where present; a fresh machine has only the generated
phantoms and Debian's invesalius-examples CT volume.
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
PY = "/usr/bin/python3"


def run(name: str, cmd: list[str], env: dict) -> bool:
    print(f"\n== {name}: {' '.join(cmd)}", flush=True)
    t = time.perf_counter()
    rc = subprocess.call(cmd, env=env)
    print(f"== {name}: {'ok' if rc == 0 else f'FAILED (exit {rc})'} in {time.perf_counter() - t:.1f} s", flush=True)
    return rc == 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=os.path.join(ROOT, "out"))
    ap.add_argument("--quick", action="store_true", help="small sizes (for the test suite)")
    args = ap.parse_args(argv)
    out = os.path.abspath(args.out)
    os.makedirs(out, exist_ok=True)
    env = dict(os.environ)
    env.setdefault("PYTHONPATH", os.path.join(ROOT, "build", "python"))
    ok = True

    table = [PY, os.path.join(HERE, "table1.py"), "--json", os.path.join(out, "table1.json")]
    ok &= run("table 1", table + (["--quick"] if args.quick else []), env)

    render = os.path.join(HERE, "render.py")
    if os.path.exists(render):
        size = "96" if args.quick else "256"
        views, det = ("48", "48") if args.quick else ("128", "128")
        for field in ("d2vr", "grid"):
            for mode, extra in (("iso", ["--iso", "0.5"]), ("dvr", [])):
                name = f"ml_{mode}_{field}"
                cmd = [PY, render, "--phantom", "ml", "--views", views, "--detector", det, "--field", field,
                       "--grid", det, "--mode", mode, "--size", size, "--elevation", "60", "--out", os.path.join(out, name + ".png"),
                       "--stats-json", os.path.join(out, name + ".json")] + extra
                ok &= run(f"render {name}", cmd, env)

    pre = os.path.join(HERE, "preintegration.py")
    if os.path.exists(pre):
        ok &= run("slab artefacts: point sampling vs pre-integration", [PY, pre, "--out", out]
                  + (["--quick"] if args.quick else []), env)

    cranium = [PY, os.path.join(HERE, "cranium.py"), "--out", out] + (["--quick"] if args.quick else [])
    if subprocess.call([PY, "-c", "import os,sys; sys.exit(0 if os.path.exists("
                        "'/usr/share/doc/invesalius-examples/examples/Cranium.inv3') else 1)"]) == 0:
        ok &= run("real CT volume (Cranium), scanned and rendered three ways", cranium, env)
    else:
        print("(invesalius-examples not installed: skipping the Cranium volume; `make deps` installs it)")

    report = os.path.join(HERE, "report.py")
    if os.path.exists(report):
        ok &= run("error vs time report", [PY, report, "--out", out] + (["--quick"] if args.quick else []), env)

    blender_demo = os.path.join(HERE, "blender_demo.py")
    blender = shutil.which("blender")
    if os.path.exists(blender_demo) and blender:
        cmd = [blender, "-b", "--factory-startup", "-noaudio", "--python-exit-code", "1", "--python", blender_demo,
               "--", "--out", out] + (["--quick"] if args.quick else [])
        ok &= run("blender", cmd, env)
    elif os.path.exists(blender_demo):
        print("(blender not found: skipping the Blender step; `make deps` installs it)")

    print(f"\nDemo outputs in {out}:")
    for name in sorted(os.listdir(out)):
        print("  " + name)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
