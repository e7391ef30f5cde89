"""Classification speed and accuracy: the fast CNN path vs ONNX Runtime vs eager PyTorch, and vs classical classifiers.

Usage::

    .venv/bin/python benchmarks/classify.py [--cells 20000] [--compare-cells 100000] [--quick]

Prints

0. the compiled kernel (``backend="native"``, the default where it is built),
   the NumPy kernel (``backend="fast"``) and the ONNX Runtime path that
   shipped before them (``backend="onnx"``, one thread: the default then),
   end to end (polygons -> labels) on ``--compare-cells`` Voronoi cells, all
   timed in this process, interleaved (best of 3 each), on one thread and on
   all usable cores, with the ratios to ONNX Runtime on one thread and on as
   many threads, and the label agreement; then every backend on the test
   split of every shipped model (regenerated from its metadata) with its
   accuracy;
1. end-to-end polygons/s (rasterize + classify) of ``classify.load("cnn4")``
   on the cells of a Voronoi mesh, for a few ONNX Runtime thread / batch
   settings;
2. in the same run, the baseline: the same weights in a plain eager PyTorch
   forward pass (``torch.no_grad``, batches of 256) with per-polygon
   rasterization in a Python loop, and the ratio;
3. accuracy and speed of cnn4, cnn4-weak, Procrustes and corner counting on
   the test split of cnn4 (regenerated from its metadata: same seed, same
   parameters) and on cells of refined meshes with known labels
   (see :func:`refined_cells`), plus the label
   histogram of each classifier on Voronoi cells (no ground truth there);
4. the cost of the engine's guard: one CNN-RP step with cnn4-ranked and cnn4,
   guard on and off (``guard=False``), and the ratio, on Voronoi meshes of
   ``--cells`` cells and on the paper's four grids (three steps each), alone
   with ``--only-guard`` (``--repeat`` times: best kept, and the median and quartiles of the ratios of
   adjacent on / off runs, which a drifting machine load moves far less than the ratio of the bests).

PyTorch is needed only for the baseline (the extra ``train``).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

import polyrefine as pr
from polyrefine import classify, meshes, raster, shapes


def timed(fn, *args, repeat=3):
    best = np.inf
    out = None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn(*args)
        best = min(best, time.perf_counter() - t)
    return best, out


def torch_baseline(meta_json, polys):
    """Eager PyTorch forward of the same weights, rasterizing one polygon at a time."""
    import onnx
    import torch
    from onnx import numpy_helper

    from polyrefine.train import PaperCNN

    torch.set_num_threads(min(2, len(os.sched_getaffinity(0))))
    clf = classify.load("cnn4")
    model = onnx.load(str(clf.onnx_path))
    init = {i.name: numpy_helper.to_array(i) for i in model.graph.initializer}
    convs = [n for n in model.graph.node if n.op_type == "Conv"]
    gemm = [n for n in model.graph.node if n.op_type == "Gemm"][0]
    net = PaperCNN(len(clf.labels), clf.image_size)
    tconvs = [m for m in net.modules() if isinstance(m, torch.nn.Conv2d)]
    bns = [m for m in net.modules() if isinstance(m, torch.nn.BatchNorm2d)]
    with torch.no_grad():
        # the export folded each BatchNorm into its convolution: copy the folded
        # weights and make the BatchNorms identities (same function, same weights)
        for tc, bn, node in zip(tconvs, bns, convs):
            tc.weight.copy_(torch.from_numpy(init[node.input[1]].copy()))
            tc.bias.copy_(torch.from_numpy(init[node.input[2]].copy()))
            bn.weight.fill_(1.0)
            bn.bias.zero_()
            bn.running_mean.zero_()
            bn.running_var.fill_(1.0 - bn.eps)
        net.classifier.weight.copy_(torch.from_numpy(init[gemm.input[1]].copy()))
        net.classifier.bias.copy_(torch.from_numpy(init[gemm.input[2]].copy()))
    net.eval()

    def run(polys):
        imgs = np.stack([raster.rasterize([p])[0] for p in polys])  # the per-polygon loop
        out = []
        with torch.no_grad():
            for b0 in range(0, len(imgs), 256):
                x = torch.from_numpy(imgs[b0 : b0 + 256]).unsqueeze(1).float()
                out.append(torch.softmax(net(x), 1).numpy())
        return np.concatenate(out)

    return run


def test_split(meta, quick):
    """Polygons and labels of a model's test split, regenerated from its metadata (same seed and parameters)."""
    from polyrefine.shapes import split_indices

    srng = np.random.default_rng(meta["seed"])
    data = shapes.generate(
        meta["labels"], meta["dataset"]["per_class"], params=shapes.ShapeParams(**meta["dataset"]["params"]), rng=srng
    )
    _, _, te = split_indices(data.labels, rng=srng)
    if quick:
        te = te[:2000]
    test = data.subset(te)
    return test.polygons(), test.labels


def compare_backends(n_cells, quick):
    """Native and NumPy kernels vs the ONNX Runtime path: speed ratios in one process, label agreement, accuracies."""
    from polyrefine.classify import native

    mesh = meshes.voronoi(n_cells, rng=0)
    cores = len(os.sched_getaffinity(0))
    print(
        f"\n## classification backends vs the ONNX Runtime path, {n_cells} Voronoi cells, end to end (rasterize + classify)"
    )
    print(
        f"load average before: {os.getloadavg()[0]:.2f} on {cores} usable cores; compiled kernel: "
        f"{native.variant() or 'not built'} ({native.library_path()})"
    )
    # the path that shipped before the kernels: ONNX Runtime, one thread (the default before 0.3)
    paths = {"onnx, 1 thread": classify.load("cnn4", backend="onnx", threads=1)}
    if cores > 1:
        paths[f"onnx, {cores} threads"] = classify.load("cnn4", backend="onnx", threads=cores)
    paths["numpy, 1 thread"] = classify.load("cnn4", backend="fast", threads=1)
    if native.available():
        paths["native, 1 thread"] = classify.load("cnn4", backend="native", threads=1)
        if cores > 1:
            paths[f"native, {cores} threads"] = classify.load("cnn4", backend="native", threads=cores)
    default = classify.load("cnn4")
    paths[f"default ({default.backend}, {default.threads} thr.)"] = default
    best = dict.fromkeys(paths, np.inf)
    labels = {}
    for _ in range(2 if quick else 3):
        for key, clf in paths.items():  # interleaved, so that a change of load hits all alike
            t = time.perf_counter()
            labels[key] = clf.predict(mesh)
            best[key] = min(best[key], time.perf_counter() - t)
    base = best["onnx, 1 thread"]
    for key, clf in paths.items():
        same = best.get(f"onnx, {clf.threads} threads" if clf.threads > 1 else "onnx, 1 thread", np.nan)
        print(
            f"  cnn4 {key:24s}: {n_cells / best[key]:9,.0f} polygons/s, {base / best[key]:5.2f}x onnx 1 thread, "
            f"{same / best[key]:5.2f}x onnx at {clf.threads} thread(s); same labels as onnx on "
            f"{100 * np.mean(labels[key] == labels['onnx, 1 thread']):.3f}%"
        )
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    seen = {}
    backends = ["fast"] + (["native"] if native.available() else [])
    for name in ("cnn4", "cnn6", "cnn4-weak"):
        ref = classify.load(name, backend="onnx")
        key = (tuple(ref.labels), ref.metadata["seed"], ref.metadata["dataset"]["per_class"])
        if key not in seen:
            seen[key] = test_split(ref.metadata, quick)
        polys, truth = seen[key]
        lr, tr, pr_ = ref.predict(mesh), ref.predict(polys), ref.predict_proba(polys)
        for backend in backends:
            fast = classify.load(name, backend=backend)
            lf, tf, pf = fast.predict(mesh), fast.predict(polys), fast.predict_proba(polys)
            print(
                f"  {name:9s} {backend:6s}: same labels on {100 * np.mean(lf == lr):.3f}% of the Voronoi cells ({np.sum(lf != lr)} differ), "
                f"{100 * np.mean(tf == tr):.3f}% of the test split ({len(truth)}); test accuracy {backend} {100 * np.mean(tf == truth):.2f}% "
                f"onnx {100 * np.mean(tr == truth):.2f}% (metadata {100 * ref.metadata['test_accuracy']:.2f}%); "
                f"max |p - p_onnx| {np.abs(pf - pr_).max():.1e}"
            )


def refined_cells(n_voronoi, rng):
    """Cells of refined meshes whose label is known.

    - children of MP refinement of a Voronoi mesh are quadrilaterals, but next
      to a Voronoi vertex of interior angle near 180 degrees they look like
      triangles; so the set is reported whole and restricted to children whose
      four corners all turn by at least 45 degrees (unambiguous quadrilaterals);
    - children of MP refinement of a triangle mesh: quadrilaterals (kites);
    - children of two CNN-RP refinements of a triangle mesh: triangles, many
      with hanging nodes.
    """
    vor = meshes.voronoi(n_voronoi, rng=rng)
    mp = pr.refine(vor, strategy="mp").polygons()
    clear = classify.CornerClassifier(threshold=45).count(mp) == 4
    tri = meshes.triangles(12)
    mp_tri = pr.refine(tri, strategy="mp").polygons()
    cnn4 = classify.load("cnn4")
    rp = pr.refine(pr.refine(tri, strategy="cnn-rp", classifier=cnn4), strategy="cnn-rp", classifier=cnn4).polygons()
    mp_clear = [p for p, c in zip(mp, clear) if c]
    return {
        "MP children of Voronoi cells (4)": (mp, np.full(len(mp), 4)),
        "same, 4 clear corners (4)": (mp_clear, np.full(len(mp_clear), 4)),
        "MP children of triangles (4)": (mp_tri, np.full(len(mp_tri), 4)),
        "CNN-RP x2 children of triangles (3)": (rp, np.full(len(rp), 3)),
    }


def compare_guard(n, repeat=3, paper_steps=3):
    """The cost of the engine's guard (docs/design.md#rule-guard): one CNN-RP step (classification included)
    with the guard and with it off (``guard=False``), for cnn4-ranked and cnn4 and both orders, interleaved
    in this process, ``repeat`` times; the ratio on versus off is the guard's cost: of the best times, and the
    median (quartiles) of the ratios of adjacent on / off runs.

    Meshes: ``voronoi(n)`` for two seeds, and the paper's four grids, each through ``paper_steps`` uniform
    CNN-RP steps (the Table 1 workload: the step count is summed over the grids and steps). Guard on and
    off refine the same inputs: the meshes of the guarded sequence (off, the non-convex cells of later
    steps would be read by the network and the sequence would hold other meshes, so the ratio would
    compare other work). Wall seconds (CPU seconds, both threads of the classifier included, in brackets).
    """
    cases = [(f"voronoi({n}, rng={seed})", [meshes.voronoi(n, rng=seed)], 1) for seed in (5, 6)]
    cases.append((f"paper grids x{paper_steps}", list(meshes.paper_meshes().values()), paper_steps))
    for name in ("cnn4-ranked", "cnn4"):
        clf = classify.load(name)
        for label, grids, steps in cases:
            for order in ("sequential", "simultaneous"):
                inputs = []  # every step's input: the guarded sequence
                for mesh in grids:
                    for _ in range(steps):
                        inputs.append(mesh)
                        mesh = pr.refine(mesh, "cnn-rp", classifier=clf, order=order)
                best = {g: [np.inf, np.inf] for g in (False, True)}
                guarded = cells = 0
                pairs = []  # on / off of adjacent runs: the machine's drifts cancel in each pair
                for rep in range(repeat):
                    walls = {}
                    for guard in (False, True) if rep % 2 == 0 else (True, False):  # alternated: no order bias
                        wall = cpu = 0.0
                        g_cells = n_cells = 0
                        for mesh in inputs:
                            t, c = time.perf_counter(), time.process_time()
                            r = pr.refine(mesh, "cnn-rp", classifier=clf, order=order, guard=guard, result=True)
                            wall += time.perf_counter() - t
                            cpu += time.process_time() - c
                            n_cells += mesh.n_cells
                            g_cells += int(r.guarded.sum()) if r.guarded is not None else 0
                        best[guard] = [min(best[guard][0], wall), min(best[guard][1], cpu)]
                        walls[guard] = wall
                        if guard:
                            guarded, cells = g_cells, n_cells
                    pairs.append(walls[True] / walls[False])
                (w0, c0), (w1, c1) = best[False], best[True]
                q1, med, q3 = np.percentile(pairs, [25, 50, 75])
                print(
                    f"{name:12s} {label:22s} {order:12s} CNN-RP: guard off {w0:7.3f} s ({c0:6.3f}), on {w1:7.3f} s "
                    f"({c1:6.3f}), ratio x{w1 / w0:.3f} (CPU x{c1 / c0:.3f}), paired median x{med:.3f} [{q1:.3f}, {q3:.3f}]; "
                    f"{guarded} of {cells} cells guarded "
                    f"({guarded / max(cells, 1):.2%})",
                    flush=True,
                )


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", type=int, default=20000)
    ap.add_argument("--compare-cells", type=int, default=100000, help="Voronoi cells of the backend comparison")
    ap.add_argument("--only-compare", action="store_true", help="stop after the backend comparison")
    ap.add_argument("--quick", action="store_true", help="fewer cells and repeats")
    ap.add_argument(
        "--only-guard",
        action="store_true",
        help="only the cost of the engine's guard (one CNN-RP step, cnn4-ranked and cnn4) on --cells Voronoi cells "
        "and the paper's grids",
    )
    ap.add_argument(
        "--repeat", type=int, default=3, help="repeats of the guard's timings (best and paired median reported)"
    )
    args = ap.parse_args()
    n = 2000 if args.quick else args.cells
    rng = np.random.default_rng(0)
    print(f"usable cores: {len(os.sched_getaffinity(0))}, load average: {os.getloadavg()[0]:.2f}")
    if args.only_guard:
        compare_guard(n, args.repeat)
        return
    compare_backends(5000 if args.quick else args.compare_cells, args.quick)
    if args.only_compare:
        return
    mesh = meshes.voronoi(n, rng=rng)
    polys = mesh.polygons()
    nv = np.diff(mesh.offsets)
    print(f"Voronoi mesh: {mesh.n_cells} cells, {nv.min()}-{nv.max()} vertices (mean {nv.mean():.1f})")

    # 0. the rasterizer alone: Voronoi cells, and random star-shaped 4-12-gons
    t_r, _ = timed(raster.rasterize, polys)
    print(f"\nrasterize only, Voronoi cells: {n / t_r:,.0f} polygons/s")
    k = rng.integers(4, 13, n)
    stars = [
        np.c_[r * np.cos(t), r * np.sin(t)]
        for t, r in ((np.sort(rng.uniform(0, 2 * np.pi, kk)), rng.uniform(0.5, 1.0, kk)) for kk in k)
    ]
    t_s, _ = timed(raster.rasterize, stars)
    print(f"rasterize only, random 4-12-gons: {n / t_s:,.0f} polygons/s")

    # 1. end-to-end throughput of both backends, a few settings
    best = None
    for backend, batches in (("native", (128, 256, 512)), ("fast", (128, 256, 512)), ("onnx", (256, 1024, 4096))):
        if backend == "native" and not classify.native.available():
            continue
        for threads in (1, 2):
            for batch in batches:
                clf = classify.load("cnn4", threads=threads, batch_size=batch, backend=backend)
                t, pred = timed(clf.predict, polys)
                print(f"cnn4 backend={backend} threads={threads} batch_size={batch:5d}: {n / t:9,.0f} polygons/s")
                if best is None or t < best[0]:
                    best = (t, threads, batch, pred)
    t_default, pred = timed(classify.load("cnn4").predict, polys)
    print(f"cnn4 defaults: {n / t_default:,.0f} polygons/s")

    # 2. eager PyTorch baseline with per-polygon rasterization
    try:
        base = torch_baseline(None, polys)
    except ImportError as exc:
        print(f"\n(no baseline: {exc})")
    else:
        t_b, proba_b = timed(base, polys, repeat=1 if not args.quick else 2)
        agree = np.mean(np.asarray(classify.load("cnn4").labels)[proba_b.argmax(1)] == pred)
        print(
            f"\neager PyTorch + per-polygon rasterization: {n / t_b:,.0f} polygons/s (same labels: {100 * agree:.2f}%)"
        )
        print(f"ratio shipped path (defaults) / baseline: {t_b / t_default:.1f}x")

    # 3. accuracy / speed table
    cnn4 = classify.load("cnn4")
    m = cnn4.metadata
    from polyrefine.shapes import split_indices

    srng = np.random.default_rng(m["seed"])
    data = shapes.generate(
        m["labels"], m["dataset"]["per_class"], params=shapes.ShapeParams(**m["dataset"]["params"]), rng=srng
    )
    _, _, te = split_indices(data.labels, rng=srng)
    if args.quick:
        te = te[:2000]
    test = data.subset(te)
    sets = {"test split of cnn4": (test.polygons(), test.labels)}
    try:
        sets.update(refined_cells(500 if args.quick else 2000, rng))
    except Exception as exc:  # refinement module not available or failing: say so, keep the rest
        print(f"(no refined-mesh cells: {type(exc).__name__}: {exc})")
    clfs = {
        "cnn4": cnn4,
        "cnn4-weak": classify.load("cnn4-weak"),
        "procrustes": classify.ProcrustesClassifier(),
        "corner": classify.CornerClassifier(),
    }
    print("\n| classifier | " + " | ".join(f"{k} acc." for k in sets) + " | polygons/s (test split) |")
    print("|---|" + "---|" * (len(sets) + 1))
    for name, clf in clfs.items():
        accs = []
        for polys_s, truth in sets.values():
            accs.append(100 * np.mean(clf.predict(polys_s) == truth))
        t, _ = timed(clf.predict, sets["test split of cnn4"][0], repeat=2)
        print(f"| {name} | " + " | ".join(f"{a:.2f}%" for a in accs) + f" | {len(te) / t:,.0f} |")
    print("\nlabel histogram on the Voronoi cells (no ground truth):")
    for name, clf in clfs.items():
        h = np.bincount(clf.predict(polys), minlength=7)[3:7]
        print(f"  {name:10s} " + "  ".join(f"{L}: {100 * c / n:5.1f}%" for L, c in zip(range(3, 7), h)))
    print()
    compare_guard(n, args.repeat)


if __name__ == "__main__":
    main()
