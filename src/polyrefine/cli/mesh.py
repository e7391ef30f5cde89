"""``polyrefine mesh {triangles,voronoi,smoothed-voronoi,nonconvex} [-n N] [--seed S] -o FILE``."""

from __future__ import annotations

_KINDS = ("triangles", "voronoi", "smoothed-voronoi", "nonconvex")


def register(subparsers):
    p = subparsers.add_parser(
        "mesh",
        help="generate a mesh of the unit square",
        description="Generate a mesh of (0,1)^2 and write it (.vtu, .vtk, .off, .npz). Without -n, the paper's "
        "coarse grid of that kind: triangles 32 cells, voronoi 9, smoothed-voronoi 10, nonconvex 14.",
    )
    p.add_argument("kind", choices=_KINDS, help="mesh kind")
    p.add_argument(
        "-n",
        type=int,
        default=None,
        metavar="N",
        help="size: number of cells for voronoi and smoothed-voronoi; squares per side for triangles "
        "(2 N^2 cells); chevrons per layer for nonconvex (N + 1 layers)",
    )
    p.add_argument("--seed", type=int, default=None, help="random seed (voronoi kinds; default: the paper's)")
    p.add_argument("-o", "--output", required=True, metavar="FILE", help="mesh file to write")
    p.set_defaults(func=run)


def run(args):
    from .. import io, meshes
    from ._common import check_output

    check_output(args.output, io.FORMATS, "mesh")
    mesh = meshes.generate(args.kind, n=args.n, rng=args.seed)
    mesh.is_valid(raise_=True)
    path = io.write(args.output, mesh)
    print(f"wrote {path}: {mesh.n_cells} cells, {mesh.n_points} points")
    return 0
