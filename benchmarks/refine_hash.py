"""Fingerprints of refinement outputs, to prove a change of the engine behaviour-identical.

Refines a fixed set of meshes (the paper's four grids, three ``voronoi(300)``, one ``smoothed_voronoi(200)``,
the public meshes of ``../shared/meshes/real`` when present) with every built-in strategy, both orders and
the shipped classifiers ``cnn4`` and ``cnn4-ranked``, two steps, and prints one sha256 per case of the
refined mesh's points, cells, parents and labels. Run it before and after a change and compare::

    python benchmarks/refine_hash.py --out before.tsv
    python benchmarks/refine_hash.py --out after.tsv
    diff before.tsv after.tsv

``--quick`` keeps the generated meshes and the smaller public ones.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import sys
import time
from pathlib import Path

import numpy as np

import polyrefine as pr
from polyrefine import io, meshes

REAL = Path(
    os.environ.get("POLYREFINE_REAL_MESHES", Path(__file__).resolve().parents[2] / "shared" / "meshes" / "real")
)


def cases(quick=False):
    out = dict(meshes.paper_meshes())
    for s in range(3):
        out[f"voronoi300_{s}"] = meshes.voronoi(300, rng=s)
    out["smoothed200"] = meshes.smoothed_voronoi(200, rng=0)
    if REAL.is_dir():
        for f in sorted(REAL.glob("*.npz")):
            m = io.read(f)
            if quick and m.n_cells > 400:
                continue
            out[f.stem] = m
    return out


def fingerprint(res):
    m = res.mesh
    h = hashlib.sha256()
    for a in (m.points, m.offsets, m.connectivity, m.parent, np.asarray(res.labels)):
        a = np.ascontiguousarray(a)
        h.update(str(a.dtype).encode() + str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()[:16]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", help="write the table here too")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--steps", type=int, default=2)
    args = ap.parse_args(argv)
    rows = []
    t0 = time.perf_counter()
    for name, mesh in cases(args.quick).items():
        for strategy in ("mp", "cnn-mp", "cnn-rp"):
            for classifier in ("-",) if strategy == "mp" else ("cnn4", "cnn4-ranked"):
                for order in ("sequential", "simultaneous"):
                    m = mesh
                    digests = []
                    for _ in range(args.steps):
                        res = pr.refine(
                            m, strategy, classifier=None if classifier == "-" else classifier, order=order, result=True
                        )
                        m = res.mesh
                        digests.append(fingerprint(res))
                    row = f"{name}\t{strategy}\t{classifier}\t{order}\t{m.n_cells}\t{' '.join(digests)}"
                    rows.append(row)
                    print(row, flush=True)
    print(f"# {len(rows)} cases in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    if args.out:
        Path(args.out).write_text("\n".join(rows) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
