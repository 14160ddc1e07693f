"""Shared test setup: single-threaded numerics (2-core CI), headless plots."""

import os

import pytest

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")

try:
    import torch

    torch.set_num_threads(1)
except ImportError:  # torch is a dependency, but the MPC tests do not need it
    pass

from tests.helpers import TINY  # noqa: E402  (after the thread settings above)
from train.cli import main as cli_main  # noqa: E402


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """A tiny Minari dataset (two half-second expert episodes, the second by --resume)."""
    root = tmp_path_factory.mktemp("datasets")
    old = os.environ.get("MINARI_DATASETS_PATH")
    rc = cli_main(["collect", "--dataset-id", "solostep/tiny-v0", "--episodes", "1", "--env-kwargs", TINY,
                   "--root", str(root), "--quiet"])
    assert rc == 0
    rc = cli_main(["collect", "--dataset-id", "solostep/tiny-v0", "--episodes", "1", "--env-kwargs", TINY,
                   "--root", str(root), "--resume", "--quiet"])
    assert rc == 0
    if old is None:
        os.environ.pop("MINARI_DATASETS_PATH", None)
    else:
        os.environ["MINARI_DATASETS_PATH"] = old
    return root
