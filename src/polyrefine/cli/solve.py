"""``polyrefine solve FILE --method vem|dg --problem NAME [--degree p] [-o OUT]``.

Solve a manufactured problem on a mesh, print the number of degrees of
freedom and the errors, and optionally write the solution.

Methods are registered in :data:`METHODS`: each maps a name to a function
``run(mesh, problem, args) -> dict`` returning ``"ndofs"`` (int),
``"errors"`` (dict of str to float) and optionally ``"point_data"`` /
``"cell_data"`` (dicts of arrays written with the mesh by ``-o``).
"""

from __future__ import annotations

import numpy as np

from . import CLIError


def _run_vem(mesh, problem, args):
    from .. import vem

    if args.degree not in (None, 1):
        raise CLIError(f"--degree {args.degree}: the VEM here is lowest order (degree 1)")
    if problem.is_stokes:
        raise CLIError(f"problem {problem.name!r} is a Stokes problem; the VEM solves Poisson (use --method dg)")
    if problem.beta is not None:
        raise CLIError(f"problem {problem.name!r} has advection; the VEM solves Poisson (use --method dg)")
    sol = vem.solve_poisson(mesh, problem.f, problem.g, solver=args.solver)
    u_exact = np.full(mesh.n_points, np.nan)
    used = np.isfinite(sol.u)
    u_exact[used] = problem.u(mesh.points[used, 0], mesh.points[used, 1])
    return {
        "ndofs": sol.ndofs,
        "errors": sol.errors(problem),
        "point_data": {"u": np.nan_to_num(sol.u), "u_exact": np.nan_to_num(u_exact)},
        "cell_data": {"h1_error": sol.local_errors(problem)},
        "timings": sol.timings,
    }


def _run_dg(mesh, problem, args):
    from .. import dg

    if args.solver == "amg":
        raise CLIError("--solver amg: the PolyDG solvers use a sparse direct solver (use auto or direct)")
    idx = np.arange(mesh.n_cells)
    if problem.is_stokes:
        sol = dg.solve_stokes(mesh, problem.f, problem.g, degree=2 if args.degree is None else args.degree)
        vel, p = sol.evaluate(mesh.centroids, idx)
        cell_data = {"velocity": vel, "pressure": p}
    else:
        degree = 1 if args.degree is None else args.degree
        if problem.beta is None:
            sol = dg.solve_poisson(mesh, problem.f, problem.g, degree=degree)
        else:
            sol = dg.solve_advection_diffusion(mesh, problem.beta, problem.f, problem.g, degree=degree, nu=problem.nu)
        cell_data = {"u_centroid": sol.evaluate(mesh.centroids, idx)}
    cell_data["local_error"] = sol.local_errors(problem)
    return {"ndofs": sol.ndofs, "errors": sol.errors(problem), "cell_data": cell_data, "timings": sol.info}


#: solver methods: name -> run(mesh, problem, args) -> dict (see the module docstring)
METHODS = {"vem": _run_vem, "dg": _run_dg}


def register(subparsers):
    p = subparsers.add_parser(
        "solve",
        help="solve a manufactured problem on a mesh (VEM or PolyDG) and print the errors",
        description="Solve a manufactured problem (polyrefine.problems) on a mesh of (0, 1)^2, print the number "
        "of degrees of freedom and the errors against the exact solution and, with -o, write the mesh with the "
        "solution (VEM: point data 'u', 'u_exact'; cell data of the local errors).",
    )
    p.add_argument("file", help="mesh file (any format polyrefine.io reads)")
    p.add_argument("--method", default="vem", help=f"discretization: {', '.join(METHODS)} (default vem)")
    p.add_argument("--problem", default="sine", help="manufactured problem name (default sine)")
    p.add_argument("--degree", type=int, default=None, help="polynomial degree (dg; vem is degree 1)")
    p.add_argument("--solver", default="auto", choices=["auto", "direct", "amg"], help="linear solver (default auto)")
    p.add_argument("-o", "--output", help="write the mesh with the solution here (format from the extension)")
    p.set_defaults(func=run)


def run(args):
    from .. import problems
    from ..io import read, write

    if args.method not in METHODS:
        raise CLIError(f"unknown method {args.method!r}; valid: {', '.join(METHODS)}")
    problem = problems.get(args.problem)
    mesh = read(args.file)
    res = METHODS[args.method](mesh, problem, args)
    print(f"{args.file}: {mesh.n_cells} cells, method {args.method}, problem {args.problem}")
    print(f"  ndofs {res['ndofs']}")
    for name, value in res["errors"].items():
        print(f"  {name:<12s} {value:.6e}")
    if args.output:
        out = write(args.output, mesh, cell_data=res.get("cell_data"), point_data=res.get("point_data"))
        print(f"wrote {out}")
    return 0
