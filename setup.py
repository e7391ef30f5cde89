"""Build step for the one compiled part: the CNN kernel (docs/design.md §4.49).

Everything else is in pyproject.toml. The extension is optional: without a C
compiler the install succeeds and the classifier uses its NumPy kernel. The
library has no Python C API (loaded with ctypes), so any C99 compiler works.
"""

import os

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "polyrefine.classify._cnn",
            sources=["src/polyrefine/classify/_cnn.c"],
            extra_compile_args=[] if os.name == "nt" else ["-O3", "-std=gnu99"],
            optional=True,
        )
    ]
)
