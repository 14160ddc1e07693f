"""The leaderboard (``python -m train.leaderboard``) from small synthetic results files: the
figures of each row, the paired comparison with mpc, a baseline's budget, a byte-identical
rerun, ``--check``, and bad input; and the committed section is what the committed files give."""

import json
import math
from pathlib import Path

import pytest

from train import leaderboard
from train.leaderboard import BEGIN, END
from train.stats import paired, wilson

ROOT = Path(__file__).resolve().parents[1]
PROV = {"code": "solostep==0.1.0 git 0123456789abcdef0123456789abcdef01234567",
        "host": {"cpu": "Test CPU 9000", "cpu_count": 4, "torch_cpu_capability": "AVX2"}}
DOC = "# Results\n\nintro\n\n## Leaderboard\n\ntext\n\n" + BEGIN + "\nold\n" + END + "\n\n## Other\n\nkept\n"


def _episode(seed, success, ret, vel_mse=0.01, energy=10.0, mgd=5.0, slip=0.02):
    return {"seed": seed, "success": success, "episode_s": 10.0 if success else 4.0, "decisions": 62,
            "return": ret, "vel_mse": vel_mse, "yaw_mse": 0.0, "foot_slip": slip, "lin_vel_term_sum": 1.0,
            "energy": energy, "mgd": mgd, "mpc_failures": 0, "wall_s": 1.0}


def _write(path: Path, episodes: dict, seeds) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = {"seeds": list(seeds), "suites": {}, "results": {p: {} for p in episodes}, "episodes": episodes,
           "provenance": PROV}
    path.write_text(json.dumps(doc))


@pytest.fixture
def tree(tmp_path):
    """results/pushes-hard (mpc 8/10, zero 6/10), a gaps-hard file, and a baseline on seeds 5-14."""
    mpc = [_episode(s, s < 8, 70.0 + s, vel_mse=0.01 * (s + 1), energy=10.0 + s, mgd=4.0) for s in range(10)]
    zero = [_episode(s, s < 5 or s == 8, 60.0, slip=0.05) for s in range(10)]
    _write(tmp_path / "results" / "pushes-hard" / "results.json", {"mpc": {"pushes-hard": mpc},
                                                                   "zero": {"pushes-hard": zero}}, range(10))
    _write(tmp_path / "results" / "gaps-hard" / "results.json",
           {"mpc": {"gaps-hard": [_episode(s, True, 50.0) for s in range(4)]}}, range(4))
    learned = [_episode(s, s % 2 == 0, 65.0) for s in range(5, 15)]
    _write(tmp_path / "baselines" / "rl_one" / "results.json", {"residual": {"pushes-hard": learned}}, range(5, 15))
    (tmp_path / "baselines" / "rl_one" / "config.json").write_text(json.dumps(
        {"algorithm": "residual-ppo", "baseline": {"env_steps": 123456, "core_hours": 1.5}}))
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "results.md").write_text(DOC)
    return tmp_path


def _run(root, *extra):
    return leaderboard.main(["--root", str(root), *extra])


def _row(text: str, suite: str, label: str) -> list[str]:
    section = text.split(f"### {suite}\n", 1)[1].split("\n### ", 1)[0]
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if cells[0] == label:
            return cells
    raise AssertionError(f"no row {label} in {suite}")


def test_rows_hold_the_recomputed_figures(tree):
    assert _run(tree) == 0
    text = (tree / "docs" / "results.md").read_text()
    assert text.startswith("# Results\n\nintro\n\n## Leaderboard\n\ntext\n\n" + BEGIN)
    assert text.endswith(END + "\n\n## Other\n\nkept\n") and "\nold\n" not in text
    mpc = _row(text, "pushes-hard", "mpc")
    lo, hi = wilson(8, 10)
    assert mpc[1:3] == ["10", f"0.800 [{lo:.2f}, {hi:.2f}]"] and mpc[3] == "—"
    assert float(mpc[4]) == pytest.approx(74.5, abs=0.05)                       # mean of 70..79
    assert float(mpc[5]) == pytest.approx(math.sqrt(0.055), abs=5e-4)          # RMSE of vel_mse 0.01..0.10
    assert float(mpc[6]) == pytest.approx(145.0 / 40.0, abs=5e-3)              # Σ energy / Σ mgd
    assert float(mpc[7]) == pytest.approx(0.02, abs=5e-4) and mpc[8:] == ["—", "—", "[2]"]
    zero = _row(text, "pushes-hard", "zero")
    r = paired({s: s < 5 or s == 8 for s in range(10)}, {s: s < 8 for s in range(10)})
    assert (r["a_only"], r["b_only"]) == (1, 3) and r["mcnemar_p"] == pytest.approx(0.625)
    assert zero[2].startswith("0.600") and zero[3] == "−0.200 (1 / 3, p = 0.62)"
    assert float(zero[7]) == pytest.approx(0.05, abs=5e-4)
    rl = _row(text, "pushes-hard", "rl_one")   # a baseline is named by its folder, with its budget
    # shared seeds 5-9: rl walks 6 and 8, mpc 5, 6, 7
    assert rl[2].startswith("0.500") and rl[3] == "−0.200 (1 / 2, p = 1, 5 shared)"
    assert rl[8:] == ["123 456", "1.50", "[3]"]
    assert text.index("| mpc |") < text.index("| zero |") < text.index("| rl_one |")   # mpc first, then by success
    assert text.index("### pushes-hard") < text.index("### gaps-hard")                 # the suites' order
    assert "1. `results/gaps-hard/results.json`: seeds 0–3; host Test CPU 9000 (4 cores, AVX2); commit 0123456" in text
    assert "3. `baselines/rl_one/results.json`: seeds 5–14" in text
    assert "](leaderboard.png)" in text and (tree / "docs" / "leaderboard.png").is_file()


def test_a_second_run_writes_the_same_bytes(tree):
    assert _run(tree) == 0
    doc, png = (tree / "docs" / "results.md").read_bytes(), (tree / "docs" / "leaderboard.png").read_bytes()
    assert png.startswith(b"\x89PNG") and b"matplotlib" not in png.lower()   # no software / date metadata
    assert _run(tree) == 0
    assert (tree / "docs" / "results.md").read_bytes() == doc
    assert (tree / "docs" / "leaderboard.png").read_bytes() == png
    assert sorted(p.name for p in (tree / "docs").iterdir()) == ["leaderboard.png", "results.md"]


def test_check_detects_a_stale_section(tree, capsys):
    assert _run(tree, "--check") == 1                       # "old" between the markers
    assert _run(tree) == 0 and _run(tree, "--check") == 0
    doc = tree / "docs" / "results.md"
    good = doc.read_text()
    doc.write_text(good.replace("0.800", "0.900", 1))
    assert _run(tree, "--check") == 1
    assert "run python -m train.leaderboard" in capsys.readouterr().err
    doc.write_text(good.replace("kept", "kept, edited"))   # outside the markers: the section is still current
    assert _run(tree, "--check") == 0
    doc.write_text(good)
    _write(tree / "results" / "flat" / "results.json", {"mpc": {"flat": [_episode(0, True, 80.0)]}}, [0])
    assert _run(tree, "--check") == 1                       # a new results file
    assert doc.read_text() == good                          # --check writes nothing


def test_no_files_and_bad_input(tree, tmp_path, capsys):
    empty = tmp_path / "empty"
    (empty / "docs").mkdir(parents=True)
    (empty / "docs" / "results.md").write_text(DOC)
    assert _run(empty) == 0 and "No results files yet." in (empty / "docs" / "results.md").read_text()
    assert not (empty / "docs" / "leaderboard.png").exists()
    (tree / "docs" / "results.md").write_text("# no markers\n")
    capsys.readouterr()
    assert _run(tree) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and BEGIN in err[0]
    (tree / "docs" / "results.md").write_text(DOC)
    bad = tree / "results" / "pushes-hard" / "results.json"
    doc = json.loads(bad.read_text())
    del doc["episodes"]["zero"]["pushes-hard"][3]["vel_mse"]
    bad.write_text(json.dumps(doc))
    assert _run(tree) == 2
    err = capsys.readouterr().err
    assert "results/pushes-hard/results.json" in err and "lacks vel_mse" in err
    bad.write_text("[1, 2]")
    assert _run(tree) == 2 and "must hold a JSON object" in capsys.readouterr().err
    assert leaderboard.main(["--root", str(tmp_path / "nowhere")]) == 2


def test_committed_leaderboard_is_current():
    """docs/results.md's section is what results/ and baselines/ give (regenerate it after adding results)."""
    assert leaderboard.main(["--root", str(ROOT), "--check"]) == 0


def test_solostep_leaderboard_subcommand(tree, capsys):
    from train.cli import main

    assert main(["leaderboard", "--root", str(tree)]) == 0
    assert main(["leaderboard", "--root", str(tree), "--check"]) == 0
    assert "up to date (4 rows)" in capsys.readouterr().out
