"""Build of the two compiled modules (numeric kernels in C), each in the layer whose
formulas it holds: ``envs._native`` (``envs/_native.c``: robot kinematics, the leg-torque
law, PyBullet's state read) and ``mpc._native`` (``mpc/_native.c``: references, footholds,
swing trajectories). Both include ``native_common.h`` (the argument parsing they share).

Everything else about the package is in ``pyproject.toml``; this file only exists because
the extensions need numpy's include folder, which static configuration cannot compute.
"""

import numpy
from setuptools import Extension, setup


def _extension(name: str, source: str) -> Extension:
    return Extension(
        name,
        sources=[source],
        # the repository root, for native_common.h; `depends` puts the header in the sdist
        # and rebuilds both modules when it changes
        include_dirs=[numpy.get_include(), "."],
        depends=["native_common.h"],
        # No fused multiply-add contraction: the same rounding as the plain C reading.
        extra_compile_args=["-O2", "-ffp-contract=off"],
    )


setup(
    ext_modules=[
        _extension("envs._native", "envs/_native.c"),
        _extension("mpc._native", "mpc/_native.c"),
    ],
)
