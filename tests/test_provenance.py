"""``train.provenance``: the record of code, packages and host that results carry."""

from __future__ import annotations

import json
import subprocess

from train import provenance as prov


def test_record_names_the_commit_packages_and_host():
    rec = prov.provenance()
    assert set(rec) == {"code", "requirements", "host"}
    sha = subprocess.run(["git", "-C", str(prov._ROOT), "rev-parse", "HEAD"], capture_output=True, text=True)
    if sha.returncode == 0:       # a git checkout (CI's clone): the commit is in the record
        assert sha.stdout.strip() in rec["code"]
    names = {r.split("==")[0] for r in rec["requirements"]}
    assert {"solostep", "numpy", "pybullet", "torch", "stable-baselines3"} <= names
    host = rec["host"]
    assert host["cpu"] and host["machine"] and host["cpu_count"] >= 1
    import torch
    assert host["torch_cpu_capability"] == torch.backends.cpu.get_cpu_capability()


def test_record_is_the_same_twice_and_plain_json():
    # no time stamp: the same code on the same machine writes the same record
    a, b = prov.provenance(), prov.provenance()
    assert a == b and json.loads(json.dumps(a)) == a
    a["host"]["cpu"] = "changed"                 # callers get their own copy of the cached host
    assert prov.provenance()["host"]["cpu"] != "changed"


def test_git_outside_a_checkout_is_none(monkeypatch, tmp_path):
    monkeypatch.setattr(prov, "_ROOT", tmp_path)
    assert prov.git("rev-parse", "HEAD") is None


def test_dataset_requirements_keep_their_list():
    names = [r.split("==")[0] for r in prov.requirements()]
    assert "torch" not in names and names[0] == "solostep"


def test_rewritten_results_are_not_uncommitted_code(monkeypatch, tmp_path):
    # evaluate --out results/<suite> rewrites committed results: a second policy's run there
    # still names a clean commit; a changed source file does not
    def run(*argv):
        subprocess.run(["git", "-C", str(tmp_path), *argv], check=True, capture_output=True)
    for rel in ("envs/sim.py", "results/flat/results.json", "baselines/bc_flat/results.json", "baselines/bc_flat/config.json"):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text("0\n")
    run("init", "-q")
    run("add", ".")
    run("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "c")
    monkeypatch.setattr(prov, "_ROOT", tmp_path.resolve())

    def code() -> str:
        prov.code_permalink.cache_clear()
        return prov.code_permalink()
    try:
        assert " git " in code() and "uncommitted" not in code()
        (tmp_path / "results/flat/results.json").write_text("1\n")
        (tmp_path / "baselines/bc_flat/results.json").write_text("1\n")
        assert "uncommitted" not in code()
        (tmp_path / "baselines/bc_flat/config.json").write_text("1\n")
        assert code().endswith(" + uncommitted changes")
        run("checkout", "--", "baselines/bc_flat/config.json")
        (tmp_path / "envs/sim.py").write_text("1\n")
        assert code().endswith(" + uncommitted changes")
    finally:
        prov.code_permalink.cache_clear()
