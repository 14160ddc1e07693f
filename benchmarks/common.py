"""What every ``python -m benchmarks.<name>`` shares: the parser with ``--json PATH`` and the
ending that writes the figures there."""

from __future__ import annotations

import argparse
import json
import os

from train.jsonio import json_default

__all__ = ["bench_parser", "write_json"]


def bench_parser(doc: str) -> argparse.ArgumentParser:
    """A benchmark's parser: its module docstring's first line, and ``--json PATH``."""
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("--json", default=None, metavar="PATH", help="also write the figures to this JSON file")
    return parser


def write_json(result, path: str | None):
    """Write ``result`` to ``path`` (``--json``; ``None``: nothing) as indented JSON, numpy
    values as plain numbers and lists; returns ``result``. The file is written beside and
    renamed over ``path``, so an interrupted write leaves the previous file whole."""
    if path:
        tmp = f"{path}.tmp"
        with open(tmp, "w", encoding="utf-8") as fh:
            json.dump(result, fh, indent=2, default=json_default)
        os.replace(tmp, path)
    return result
