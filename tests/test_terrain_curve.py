"""``benchmarks.terrain_curve``: cells equal ``solostep evaluate`` on the same seeds, the
table and plot are written, bad input exits 2 with one line."""

from __future__ import annotations

import json

import pytest

from benchmarks import terrain_curve


def test_curve_cell_is_the_evaluate_cell(tmp_path, capsys):
    from train.evaluate import aggregate, run_episodes
    from train.suites import suite_kwargs

    js, png = tmp_path / "curve.json", tmp_path / "curve.png"
    assert terrain_curve.main(["--suite", "stones", "--difficulties", "0.9", "--policy", "zero", "--episodes", "2",
                               "--seed", "11", "--num-workers", "1", "--quiet", "--json", str(js), "--plot", str(png)]) == 0
    cell = json.loads(js.read_text())["curve"]["stones"]["zero"][0]
    eps = run_episodes({"name": "zero", "env_kwargs": suite_kwargs("stones", {"terrain_difficulty": 0.9}), "seed": 11},
                       [11, 12], 1, progress=False)
    assert cell["success_rate"] == aggregate(eps, 0.0)["success_rate"] == 0.0   # blind on hard stones
    assert cell["d"] == 0.9 and cell["episodes"] == 2
    assert png.stat().st_size > 1000
    assert "| zero | 0.00 [" in capsys.readouterr().out


@pytest.mark.parametrize("argv, needle", [
    (["--difficulties", "1.5"], "--difficulties must be in [0, 1]"),
    (["--learned", "dagger"], "LABEL=PATH"),
    (["--learned", "d=/no/such/model.pt"], "checkpoint not found"),
    (["--episodes", "0"], "--episodes"),
])
def test_bad_input_exits_2(argv, needle, capsys):
    with pytest.raises(SystemExit) as exc:
        terrain_curve.main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err
