#!/usr/bin/env python
"""Regenerate the artefact data shipped in this folder.

* ``sphere_holder_layout.json`` - the sphere holder's planar seat layout, solved by least squares over the
  ten centre-to-centre distances of the thesis (table 3.1), with the residual of every pair.
* ``pedal_reference.ply`` - the watertight reference mesh of the free-form pedal (metres, z up, origin at
  the centre of its footprint), built with CSG from ``simsensors.scene.artefacts.PedalParams()``.

Usage: ``python artefacts/make_artefacts.py [--check]``; ``--check`` compares instead of writing and exits
non-zero on a difference.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from simsensors.scene.artefacts import (HOLDER_LAYOUT_FILE, PEDAL_MESH_FILE, build_pedal,  # noqa: E402
                                  solve_holder_layout)


def pedal_trimesh():
    import trimesh
    m = build_pedal()
    return trimesh.Trimesh(np.array(m.vertices_m), np.array(m.faces), process=False)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="compare with the shipped files, write nothing")
    args = ap.parse_args(argv)
    ok = True

    layout = solve_holder_layout()
    print("sphere holder seats (mm, model frame):")
    for s in layout["seats"]:
        print(f"  {s['seat']}: x = {s['x_mm']:9.3f}  y = {s['y_mm']:9.3f}  z = {s['z_mm']:6.1f}")
    print("pair residuals (layout - table, mm):")
    for p in layout["pairs"]:
        print(f"  {p['pair']}: table {p['table_mm']:6.1f}  layout {p['layout_mm']:9.4f}  "
              f"residual {p['residual_mm']:+.4f}")
    print(f"  max |residual| = {layout['max_abs_residual_mm']:.4f} mm, rms = {layout['rms_residual_mm']:.4f} mm")
    text = json.dumps(layout, indent=2) + "\n"
    path = HERE / HOLDER_LAYOUT_FILE
    if args.check:
        same = path.is_file() and json.loads(path.read_text()) == layout
        print(f"{path.name}: {'up to date' if same else 'DIFFERS'}")
        ok &= same
    else:
        path.write_text(text, encoding="utf-8")
        print(f"wrote {path}")

    tm = pedal_trimesh()
    ext = tm.extents * 1e3
    print(f"pedal: {len(tm.vertices)} vertices, {len(tm.faces)} triangles, watertight={tm.is_watertight}, "
          f"volume={tm.is_volume}, size = {ext[0]:.1f} x {ext[1]:.1f} x {ext[2]:.1f} mm, "
          f"enclosed volume = {tm.volume * 1e6:.2f} cm^3")
    path = HERE / PEDAL_MESH_FILE
    if args.check:
        import trimesh
        same = False
        if path.is_file():
            ref = trimesh.load(path, force="mesh", process=False)
            same = (ref.faces.shape == tm.faces.shape and np.array_equal(ref.faces, tm.faces)
                    and np.allclose(ref.vertices, tm.vertices, atol=1e-9))
        print(f"{path.name}: {'up to date' if same else 'DIFFERS'}")
        ok &= same
    else:
        tm.export(path, file_type="ply", encoding="binary")
        print(f"wrote {path}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
