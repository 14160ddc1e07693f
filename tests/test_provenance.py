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
