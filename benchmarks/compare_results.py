"""Compare two ``polyrefine reproduce`` output folders: results.json outside ``timings``, and report.md.

Usage::

    python benchmarks/compare_results.py OLD_DIR NEW_DIR [--expect PATTERN ...]

Prints every path where the two ``results.json`` differ (values outside ``timings``; inside ``timings``
only the key structure is compared, since its values are wall times), the keys only one of them has, and
a unified diff of the two ``report.md`` with the "Wall time" line, the timing section and the summary's
machine-dependent rows left out. ``--expect`` names differences made on purpose: a key path pattern
(:mod:`fnmatch`, e.g.
``ranked_targets`` or ``ranked_studies.*.no_higher_than_mp``); the differences it matches are counted
per pattern, not listed. Exit status 0 when no other difference is left.
"""

from __future__ import annotations

import argparse
import difflib
import fnmatch
import json
import math
import re
import sys
from pathlib import Path


def diff(a, b, path="", keys_only=False):
    """Yield ``(path, what)`` for every difference of two JSON values."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in a.keys() | b.keys():
            p = f"{path}.{k}" if path else str(k)
            if k not in b:
                yield p, "only in old"
            elif k not in a:
                yield p, "only in new"
            else:
                yield from diff(a[k], b[k], p, keys_only or k == "timings")
    elif isinstance(a, list) and isinstance(b, list) and not keys_only:
        if len(a) != len(b):
            yield path, f"length {len(a)} != {len(b)}"
        else:
            for i, (x, y) in enumerate(zip(a, b, strict=True)):
                yield from diff(x, y, f"{path}[{i}]")
    elif keys_only:
        if isinstance(a, dict) != isinstance(b, dict):
            yield path, "dict in one only"
    elif isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return
    elif a != b or type(a) is not type(b):
        yield path, f"{a!r} != {b!r}"


def _report_lines(text):
    lines, timing = [], False
    for line in text.splitlines():
        if line.startswith("## "):
            timing = line.startswith("## Timing")
        if (
            line.startswith("Wall time of this run")
            or (timing and not line.startswith("## "))
            or "*(machine dependent)*" in line
        ):
            continue
        # the classification-share numbers of the differences section are timings too
        lines.append(re.sub(r"Classification share \(machine dependent\): .*", "Classification share ...", line))
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("old", type=Path)
    ap.add_argument("new", type=Path)
    ap.add_argument("--expect", nargs="*", default=[], help="key path patterns of differences made on purpose")
    args = ap.parse_args(argv)
    old = json.loads((args.old / "results.json").read_text())
    new = json.loads((args.new / "results.json").read_text())
    diffs, expected = [], {pat: [] for pat in args.expect}
    for p, what in diff(old, new):
        pat = next((pat for pat in args.expect if fnmatch.fnmatchcase(p, pat)), None)
        (expected[pat] if pat else diffs).append((p, what))
    for pat, found in expected.items():
        kinds = sorted({what for _, what in found})
        print(f"expected {pat}: {len(found)} ({', '.join(kinds)})")
    for p, what in sorted(diffs):
        print(f"results.json {p}: {what}")
    print(
        f"results.json: {len(diffs)} other differences ({'equal' if not diffs else 'DIFFERENT'} outside the "
        "expected ones; timings by keys only)"
    )
    a = _report_lines((args.old / "report.md").read_text())
    b = _report_lines((args.new / "report.md").read_text())
    ud = list(difflib.unified_diff(a, b, "old/report.md", "new/report.md", n=0, lineterm=""))
    print("\n".join(ud))
    print(f"report.md: {'equal' if not ud else 'differs'} (outside wall times and the timing section)")
    return 0 if not diffs and not ud else 1


if __name__ == "__main__":
    sys.exit(main())
