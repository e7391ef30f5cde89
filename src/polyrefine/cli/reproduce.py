"""``polyrefine reproduce --out DIR [--quick]``: the paper's study end to end."""

from __future__ import annotations

import sys

from .. import classify


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "reproduce",
        help="run the paper's whole study and write a report with every table, figure and verdict",
        description="Reproduce Antonietti & Manuzzi (2022), sections 5-6, on the shipped models: Table 1, refined "
        "meshes, quality metrics, confusion matrices, convergence of VEM and PolyDG (uniform and "
        "adaptive; Poisson, advection-diffusion, Stokes), the 93% vs 80% network comparison and the "
        "classification-time share, with the paper's classifier cnn4 (the library's default classifier is "
        f"{classify.DEFAULT}). Writes DIR/report.md, DIR/figures/*.png, DIR/meshes/*.vtu and "
        "DIR/results.json. "
        "The folder is swapped into place complete at the end: an interrupted (Ctrl-C, SIGTERM) or "
        "failed run leaves the previous report as it was; concurrent runs into one folder all succeed "
        "(the last to finish wins).",
    )
    p.add_argument(
        "--out",
        required=True,
        metavar="DIR",
        help="report folder: created, or replaced if it is empty or was written by polyrefine reproduce "
        "(it holds the marker .polyrefine-reproduce); any other folder is refused",
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help="smaller run (fewer steps, coarse initial meshes for the adaptive studies), every section",
    )
    p.add_argument(
        "--jobs",
        "-j",
        type=int,
        default=None,
        metavar="N",
        help="worker processes for the convergence runs (default: usable cores, at most 4)",
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        default=None,
        help="run the study's jobs on a Dask cluster: 'local' (a LocalCluster of --jobs workers) or a "
        "scheduler address such as tcp://host:8786 (needs the 'distributed' extra); same numbers",
    )
    p.add_argument("--no-progress", action="store_true", help="do not show progress bars")
    p.set_defaults(func=_run)


def _run(args) -> int:
    # deferred: matplotlib's import cost (~0.5 s)
    import matplotlib

    # the report's figures are files: the CLI, not the library, picks the non-interactive backend, before
    # polyrefine.reproduce imports pyplot (and every other subcommand starts without matplotlib: import cost)
    matplotlib.use("Agg")
    from ..reproduce import run

    results = run(args.out, quick=args.quick, progress=not args.no_progress, jobs=args.jobs, scheduler=args.scheduler)
    v = results["verdicts"]
    n = sum(x["verdict"] == "reproduced" for x in v.values())
    print(
        f"wrote {args.out}/report.md, {len(results['figures'])} figures and results.json: "
        f"{n} of {len(v)} claims reproduced ({results['timings']['total_seconds']:.0f} s)",
        file=sys.stdout,
    )
    return 0
