"""Benchmark: the whole pipeline on 10^4, 10^5 and 10^6 Voronoi cells.

Every phase runs in a fresh Python process, so that its peak memory is the
process's high-water mark (``resource.getrusage(RUSAGE_SELF).ru_maxrss``,
which sees NumPy's C allocations; tracemalloc does not). The peak includes
the interpreter, the imports (about 0.1-0.2 GB) and the phase's input read
from the cache. Phases:

- ``generate``: ``polyrefine.meshes.voronoi(n, rng=0)`` (clipped, checked), written to the cache;
- ``validate``: ``mesh.is_valid()``;
- ``classify``: the shipped ``cnn4`` on every cell, given as the refinement gives them;
- ``refine-sim`` / ``refine-seq``: one CNN-RP step, ``pr.refine(mesh, "cnn-rp", order=...)``,
  validation and classification included (the issue's "CNN-RP step"); the sequential order is
  skipped when it would run past ``--cap`` seconds (its process is stopped at the cap);
- ``vem``: ``pr.vem.solve_poisson`` ("auto": AMG-CG above 10^5 unknowns), assembly + solve;
- ``dg``: ``pr.dg.solve_poisson`` p = 1 ("auto": block AMG-CG above 3 x 10^5 unknowns), assembly + solve;
- ``quality``: ``pr.quality.metrics`` of the input mesh;
- ``vtu``: ``pr.io.write`` of the input mesh as .vtu.

The scaling exponent of a phase is the slope of log(seconds) against
log(cells) between consecutive sizes (1 = linear). The load average is
printed beside every phase: the development machine has 2 shared cores, so
read ratios and exponents, not seconds.

``--dask`` adds the speed-up of :func:`polyrefine.distributed.refine` on a
``LocalCluster`` (``--workers`` processes, one thread each) over the
single-process simultaneous CNN-RP step on the same mesh, in one process,
after checking that both meshes are identical (cluster start-up excluded
and printed apart).

Run::

    python benchmarks/pipeline.py                               # 1e4, 1e5, 1e6 cells
    python benchmarks/pipeline.py --sizes 10000 100000 --cap 300
    python benchmarks/pipeline.py --sizes 100000 --phases refine-sim --dask
    python benchmarks/pipeline.py --sizes 1000000 --profile dg  # cProfile of one phase (top 25)
"""

from __future__ import annotations

import os

# one BLAS thread per process: AMG-CG's many small BLAS calls wait for their threads on busy cores
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import json
import math
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PHASES = ("generate", "validate", "classify", "refine-sim", "refine-seq", "vem", "dg", "quality", "vtu")
#: the issue's targets on the 2-core machine for 10^6 input cells: (seconds, GB)
TARGETS = {"cnn-rp step": (60.0, 4.0), "vem": (30.0, 2.0), "dg": (120.0, 6.0)}
MAX_EXPONENT = 1.15


def _f(x, y):
    import numpy as np

    return 2 * np.pi**2 * np.sin(np.pi * x) * np.sin(np.pi * y)


def _peak_gb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2  # Linux: KiB


def _run_phase(phase: str, n: int, cache: Path, profile: bool = False) -> dict:
    """One phase in this (fresh) process: seconds, CPU seconds, peak memory and what the phase gave."""
    import numpy as np

    import polyrefine as pr

    path = cache / f"voronoi_{n}.npz"
    info = {}
    mesh = None
    if phase != "generate":
        mesh = pr.io.read(path, validate=False)
        _ = mesh.xy, mesh.offsets
    if phase == "classify":
        clf = pr.classify.resolve("cnn4")  # loaded (and warmed) before the clock starts
    base = _peak_gb()
    prof = None
    if profile:
        import cProfile

        prof = cProfile.Profile()
        prof.enable()
    t0, c0 = time.perf_counter(), time.process_time()
    if phase == "generate":
        m = pr.meshes.voronoi(n, rng=0)
        info["cells"] = m.n_cells
        t1 = time.perf_counter()
        pr.io.write(path, m)
        info["write_s"] = time.perf_counter() - t1
    elif phase == "validate":
        info["valid"] = bool(mesh.is_valid())
    elif phase == "classify":
        xy, off = mesh.xy, mesh.offsets.tolist()
        labels = clf.predict([xy[off[i] : off[i + 1]] for i in range(mesh.n_cells)])
        info["labels"] = np.bincount(np.asarray(labels)).tolist()
    elif phase.startswith("refine"):
        order = "simultaneous" if phase == "refine-sim" else "sequential"
        res = pr.refine(mesh, "cnn-rp", order=order, result=True)
        info.update(
            cells_out=res.mesh.n_cells,
            fallback=res.n_fallback,
            **{k + "_s": round(v, 3) for k, v in res.timings.items()},
        )
    elif phase == "vem":
        sol = pr.vem.solve_poisson(mesh, _f, 0.0)
        info.update(
            solver=sol.solver,
            iterations=sol.iterations,
            ndofs=int(sol.ndofs),
            **{k + "_s": round(v, 3) for k, v in sol.timings.items()},
        )
    elif phase == "dg":
        sol = pr.dg.solve_poisson(mesh, _f, 0.0, degree=1)
        info.update(
            solver=sol.solver,
            iterations=sol.iterations,
            ndofs=int(sol.ndofs),
            **{k + "_s": round(v, 3) for k, v in sol.timings.items()},
        )
    elif phase == "quality":
        q = pr.quality.metrics(mesh)
        info["mean_CR"] = round(float(q["CR"].mean()), 4)
    elif phase == "vtu":
        out = cache / f"voronoi_{n}.vtu"
        pr.io.write(out, mesh)
        info["MB"] = round(out.stat().st_size / 1e6, 1)
        out.unlink()
    else:
        raise SystemExit(f"unknown phase {phase!r}")
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    if prof is not None:
        import io
        import pstats

        prof.disable()
        s = io.StringIO()
        pstats.Stats(prof, stream=s).sort_stats("cumulative").print_stats(25)
        s2 = io.StringIO()
        pstats.Stats(prof, stream=s2).sort_stats("tottime").print_stats(15)
        info["profile"] = s.getvalue() + "\n" + s2.getvalue()
    return dict(
        phase=phase, n=n, seconds=wall, cpu=cpu, peak_gb=_peak_gb(), input_gb=base, load=os.getloadavg()[0], **info
    )


def _dask(n: int, cache: Path, workers: int, repeats: int) -> dict:
    """Speed-up of distributed.refine over one process (both simultaneous CNN-RP, identical output)."""
    import numpy as np

    import polyrefine as pr
    from polyrefine import distributed

    mesh = pr.io.read(cache / f"voronoi_{n}.npz", validate=False)
    pr.classify.resolve("cnn4")
    t0 = time.perf_counter()
    client = distributed.local_cluster(n_workers=workers, threads_per_worker=1, processes=True)
    start = time.perf_counter() - t0
    # each worker loads cnn4 once (not timed below)
    client.run(lambda: pr.classify.resolve("cnn4") and None)
    single, dist = [], []
    try:
        for _ in range(repeats):  # interleaved, best of repeats
            t = time.perf_counter()
            ref = pr.refine(mesh, "cnn-rp", order="simultaneous")
            single.append(time.perf_counter() - t)
            t = time.perf_counter()
            got = distributed.refine(mesh, "cnn-rp", client=client, result=True)
            dist.append(time.perf_counter() - t)
            same = (
                np.array_equal(ref.points, got.mesh.points)
                and np.array_equal(ref.connectivity, got.mesh.connectivity)
                and np.array_equal(ref.offsets, got.mesh.offsets)
                and np.array_equal(ref.parent, got.mesh.parent)
            )
            del ref
    finally:
        client.close()
        client.cluster.close()
    return dict(
        n=n,
        workers=workers,
        single_s=min(single),
        dask_s=min(dist),
        speedup=min(single) / min(dist),
        identical=bool(same),
        cluster_start_s=start,
        dask_timings={k: round(v, 2) for k, v in got.timings.items()},
        load=os.getloadavg()[0],
    )


def _child(args) -> int:
    if args.child == "dask":
        out = _dask(args.n, Path(args.cache), args.workers, args.repeats)
    else:
        out = _run_phase(args.child, args.n, Path(args.cache), profile=args.profile_child)
    print("RESULT " + json.dumps(out))
    return 0


def _spawn(phase, n, cache, timeout, args, profile=False):
    cmd = [
        sys.executable,
        __file__,
        "--child",
        phase,
        "--n",
        str(n),
        "--cache",
        str(cache),
        "--workers",
        str(args.workers),
        "--repeats",
        str(args.repeats),
    ]
    if profile:
        cmd.append("--profile-child")
    env = dict(os.environ)
    src = str(Path(__file__).resolve().parents[1] / "src")
    env["PYTHONPATH"] = src + os.pathsep + env.get("PYTHONPATH", "")
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)
    except subprocess.TimeoutExpired:
        return dict(phase=phase, n=n, skipped=f"stopped at the cap of {timeout:.0f} s", seconds=None)
    for line in p.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:])
    return dict(phase=phase, n=n, skipped="failed: " + (p.stderr.strip().splitlines() or ["?"])[-1], seconds=None)


def _exponent(t0, t1, n0, n1):
    if not t0 or not t1 or n1 == n0:
        return None
    return math.log(t1 / t0) / math.log(n1 / n0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=float, nargs="+", default=[1e4, 1e5, 1e6])
    ap.add_argument("--phases", nargs="+", default=list(PHASES), choices=PHASES)
    ap.add_argument(
        "--cap", type=float, default=600.0, help="seconds after which a phase is stopped (sequential refine)"
    )
    ap.add_argument("--cache", default=None, help="folder for the generated meshes (default: a temporary one)")
    ap.add_argument("--dask", action="store_true", help="also measure distributed.refine's speed-up at each size")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--profile", default=None, choices=PHASES, help="cProfile this phase at the largest size")
    ap.add_argument("--json", default=None, help="also write all results to this file")
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--n", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--profile-child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        return _child(args)
    tmp = None
    if args.cache is None:
        tmp = tempfile.TemporaryDirectory(prefix="polyrefine-pipeline-")
        cache = Path(tmp.name)
    else:
        cache = Path(args.cache)
        cache.mkdir(parents=True, exist_ok=True)
    sizes = [int(s) for s in args.sizes]
    print(f"load average at start: {os.getloadavg()}  cores: {os.cpu_count()}", flush=True)
    results = {}
    for n in sizes:
        phases = list(args.phases)
        if "generate" not in phases and not (cache / f"voronoi_{n}.npz").exists():
            phases.insert(0, "generate")
        for ph in phases:
            r = _spawn(ph, n, cache, args.cap if ph == "refine-seq" else 3600, args)
            results[(ph, n)] = r
            if r.get("seconds") is None:
                print(f"{n:>8} {ph:<11} {r['skipped']}", flush=True)
                continue
            extra = {
                k: v
                for k, v in r.items()
                if k not in ("phase", "n", "seconds", "cpu", "peak_gb", "input_gb", "load", "profile")
            }
            print(
                f"{n:>8} {ph:<11} {r['seconds']:8.2f} s  cpu {r['cpu']:8.2f} s  peak {r['peak_gb']:5.2f} GB  "
                f"(inputs {r['input_gb']:.2f})  load {r['load']:.1f}  {extra}",
                flush=True,
            )
        if args.dask:
            r = _spawn("dask", n, cache, 3600, args)
            results[("dask", n)] = r
            print(f"{n:>8} dask        {r}", flush=True)
    if args.profile:
        r = _spawn(args.profile, sizes[-1], cache, 3600, args, profile=True)
        print(r.get("profile", r))
    # table with exponents between consecutive sizes
    print()
    print(
        "| phase | "
        + " | ".join(f"{n:.0e} s / GB" for n in sizes)
        + " | exponent "
        + " | ".join(f"{a:.0e}->{b:.0e}" for a, b in zip(sizes, sizes[1:]))
        + " |"
    )
    print("|---" * (1 + len(sizes) + max(1, len(sizes) - 1)) + "|")
    for ph in args.phases:
        cells, exps = [], []
        for n in sizes:
            r = results.get((ph, n), {})
            cells.append("-" if r.get("seconds") is None else f"{r['seconds']:.2f} / {r['peak_gb']:.2f}")
        for a, b in zip(sizes, sizes[1:]):
            ra, rb = results.get((ph, a), {}), results.get((ph, b), {})
            e = _exponent(ra.get("seconds"), rb.get("seconds"), a, b)
            exps.append("-" if e is None else f"{e:.2f}" + (" (over 1.15)" if round(e, 2) > MAX_EXPONENT else ""))
        print(f"| {ph} | " + " | ".join(cells) + " | " + " | ".join(exps or ["-"]) + " |")
    big = max(sizes)
    if big >= 10**6:
        print(f"\ntargets at {big} cells (seconds, GB):")
        for name, ph in (("cnn-rp step", "refine-sim"), ("vem", "vem"), ("dg", "dg")):
            r = results.get((ph, big), {})
            ts, tg = TARGETS[name]
            if r.get("seconds") is None:
                print(f"  {name}: not measured")
                continue
            print(
                f"  {name}: {r['seconds']:.1f} s (target {ts:.0f}, x{r['seconds'] / ts:.2f}), "
                f"{r['peak_gb']:.2f} GB (target {tg:.0f}, x{r['peak_gb'] / tg:.2f})"
            )
    if args.json:
        Path(args.json).write_text(json.dumps([v for v in results.values()], indent=1, default=str))
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
