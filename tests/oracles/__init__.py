"""Test oracles: independent formulations that the product code is checked against (not part of the installed package)."""
