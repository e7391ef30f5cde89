"""Train the shipped models (or one of them) and report the time of each phase.

Usage::

    nice -n 10 .venv/bin/python benchmarks/train.py cnn4 [--out DIR]

Without ``--out`` the files go to ``src/polyrefine/classify/models`` (this is
how the shipped ``cnn4``, ``cnn6``, ``cnn4-weak`` and ``cnn4-ranked`` were produced; the recipes
are :data:`polyrefine.train.RECIPES`). Prints dataset / training / test time
and the test accuracy for each model.

The study behind the outcome-ranked labeler's criterion is ``benchmarks/labeling.py``.
"""

import argparse
import logging
import os
from pathlib import Path

# idle OpenMP threads must sleep, not spin: on a shared machine spinning
# threads slow training down several times
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from polyrefine import train  # noqa: E402

MODELS = Path(__file__).resolve().parents[1] / "src" / "polyrefine" / "classify" / "models"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", default=list(train.RECIPES), help="recipes (default: all)")
    ap.add_argument("--out", default=str(MODELS))
    ap.add_argument("--progress", action="store_true")
    ap.add_argument("--threads", type=int, default=2, help="torch threads (1 is faster when the cores are busy)")
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    print(f"CPU cores usable: {len(os.sched_getaffinity(0))}")
    for name in args.names:
        recipe = train.RECIPES[name]
        meta = train.train(
            args.out,
            name=name,
            progress=args.progress,
            threads=args.threads,
            notes=f"recipe polyrefine.train.RECIPES[{name!r}]",
            **recipe,
        )
        t = meta["time_s"]
        print(
            f"{name}: labels {meta['labels']}, {meta['dataset']['per_class']} per class, "
            f"steps {meta['training']['steps']} ({meta['training']['stopped']}), test accuracy {100 * meta['test_accuracy']:.2f}%"
        )
        print(
            f"  time: dataset {t['dataset']:.1f} s + train {t['train']:.1f} s + test {t['test']:.1f} s = {t['total']:.1f} s "
            f"(process CPU time {t['cpu']:.1f} s, {args.threads} thread(s))"
        )


if __name__ == "__main__":
    main()
