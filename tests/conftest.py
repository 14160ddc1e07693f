"""Shared test setup: single-threaded numerics (2-core CI), headless plots."""

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")

try:
    import torch

    torch.set_num_threads(1)
except ImportError:  # torch is a dependency, but the MPC tests do not need it
    pass
