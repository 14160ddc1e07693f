"""Build of the one compiled module, ``mpc._native`` (the control stack's numeric kernels in C).

Everything else about the package is in ``pyproject.toml``; this file only exists because
the extension needs numpy's include folder, which static configuration cannot compute.
"""

import numpy
from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "mpc._native",
            sources=["mpc/_native.c"],
            include_dirs=[numpy.get_include()],
            # No fused multiply-add contraction: the same rounding as the plain C reading.
            extra_compile_args=["-O2", "-ffp-contract=off"],
        )
    ],
)
