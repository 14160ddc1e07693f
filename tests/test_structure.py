"""The layout rules of the repository and its small shared helpers: the product packages
never import the tests or crocoddyl (a test oracle), the argument checks, the numpy → JSON
encoder and the benchmarks' shared ending."""

import ast
import json
from pathlib import Path

import numpy as np
import pytest

from tests.helpers import function_imports_and_prints

ROOT = Path(__file__).resolve().parents[1]
PRODUCT = ("envs", "mpc", "agents", "train", "benchmarks")


def _imports(path: Path):
    """Every module name imported by ``path`` (absolute names; relative ones as ``.name``)."""
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, [alias.name]
        elif isinstance(node, ast.ImportFrom):
            yield "." * node.level + (node.module or ""), [a.name for a in node.names]


def test_product_code_imports_neither_tests_nor_crocoddyl():
    bad = []
    for package in PRODUCT:
        for path in (ROOT / package).rglob("*.py"):
            for module, _ in _imports(path):
                if module.split(".")[0] in ("tests", "crocoddyl"):
                    bad.append(f"{path.relative_to(ROOT)}: {module}")
    assert not bad, bad
    assert not (ROOT / "mpc" / "crocoddyl_reference.py").exists()
    assert (ROOT / "tests" / "oracles" / "crocoddyl_reference.py").is_file()


def _imported_packages(path: Path, package: str) -> set:
    """The top-level packages ``path`` imports, a relative import resolved from ``package``."""
    names = set()
    for module, _ in _imports(path):
        names.add(package if module.startswith(".") else module.split(".")[0])
    return names


@pytest.mark.parametrize("module", ["sim.py", "kinematics.py"])
def test_simulator_and_kinematics_do_not_import_the_mpc(module):
    """The simulator and the robot's kinematics are below the MPC: their compiled kernels
    (state_vector, kinematics) are envs._native's, not the MPC package's."""
    assert "mpc" not in _imported_packages(ROOT / "envs" / module, "envs")


def test_mpc_does_not_import_envs():
    bad = [str(path.relative_to(ROOT)) for path in (ROOT / "mpc").rglob("*.py")
           if "envs" in _imported_packages(path, "mpc")]
    assert not bad, bad


def test_each_compiled_kernel_lives_in_its_layer():
    """envs/_native.c holds the robot's kernels, mpc/_native.c the MPC's; the argument
    parsing they share is written once (native_common.h)."""
    import envs._native
    import mpc._native

    def kernels(module):
        return {name for name in dir(module) if not name.startswith("_") and callable(getattr(module, name))}

    assert kernels(envs._native) == {"kinematics", "leg_torques", "state_vector", "quat_to_matrix"}
    assert kernels(mpc._native) == {"arc_displacement", "reference", "footholds", "swing_fit", "swing_evaluate"}
    assert envs._native.MODEL_SIZE == 7 + 4 * (3 * envs._native.JOINT_SIZE + 3)
    for source in ("envs/_native.c", "mpc/_native.c"):
        text = (ROOT / source).read_text(encoding="utf-8")
        assert '#include "native_common.h"' in text
        assert "static int parse_arrays(" not in text and "static PyArrayObject *as_array(" not in text


#: What envs/ may import inside a function: plotting, the learning and cluster stacks.
LAZY_IMPORTS = ("matplotlib", "torch", "ray")


def test_envs_import_at_module_level_and_log_without_print():
    """envs/ imports its dependencies once, at the top of each module (the plotting and the
    learning and cluster stacks excepted: not every user of the simulator has them loaded),
    and reports through logging, never print."""
    bad = []
    for path in (ROOT / "envs").rglob("*.py"):
        imports, prints = function_imports_and_prints(path)
        rel = path.relative_to(ROOT)
        bad += [f"{rel}:{line}: {module}" for _, module, line in imports if module.split(".")[0] not in LAZY_IMPORTS]
        bad += [f"{rel}:{line}: print" for line in prints]
    assert not bad, bad


def test_one_definition_of_the_quaternion_matrix_and_the_state_layout():
    """The quaternion's rotation matrix and the state vector's layout are written once, in
    envs/_native.c; the Python names are derived from the compiled module."""
    import envs._native
    from envs.sim import STATE_SLICES

    formula = "2 * (x * y - z * w)"   # an entry of the matrix only (the yaw formula shares others)
    holders = [str(path.relative_to(ROOT)) for package in PRODUCT for path in (ROOT / package).rglob("*.py")
               if formula in path.read_text(encoding="utf-8")]
    assert holders == [], holders
    assert (ROOT / "envs" / "_native.c").read_text(encoding="utf-8").count(formula) == 1
    assert {name: (sl.start, sl.stop - sl.start) for name, sl in STATE_SLICES.items()} == \
        {name: (start, size) for name, start, size in envs._native.STATE_LAYOUT}


@pytest.mark.parametrize("package", ["train", "benchmarks"])
def test_no_private_names_imported_across_modules(package):
    bad = []
    for path in (ROOT / package).rglob("*.py"):
        for module, names in _imports(path):
            private = [n for n in names if n.startswith("_") and not n.startswith("__")]
            if private:
                bad.append(f"{path.relative_to(ROOT)}: from {module} import {', '.join(private)}")
    assert not bad, bad


def test_check_number_messages():
    from train.checks import check_choice, check_number

    assert check_number("--n", 3, 0, lo_open=True) == 3
    for args, kw, message in [
        ((0, 0), {"lo_open": True}, "--n must be > 0, got 0"),
        ((-1, 0), {}, "--n must be >= 0, got -1"),
        ((2, -5, 1), {}, "--n must be in [-5, 1], got 2"),
        ((0.0, 0, 1), {"lo_open": True}, "--n must be in (0, 1], got 0.0"),
        ((float("nan"), 0), {}, "--n must be >= 0, got nan"),
        ((float("inf"),), {}, "--n must be a finite number, got inf"),
        (("3", 0), {}, "--n must be >= 0, got 3"),
        ((True, 0), {}, "--n must be >= 0, got True"),
    ]:
        with pytest.raises(ValueError) as exc:
            check_number("--n", *args, **kw)
        assert str(exc.value) == message
    assert check_choice("--base", "mpc", ("mpc", "heuristic")) == "mpc"
    with pytest.raises(ValueError, match="--base must be one of mpc, heuristic, got 'x'"):
        check_choice("--base", "x", ("mpc", "heuristic"))


def test_json_default_and_to_jsonable():
    from train.jsonio import json_default, to_jsonable

    doc = {"a": np.arange(3), "b": np.float32(0.5), "c": np.int64(7), "d": (1, 2), "e": np.bool_(True)}
    assert json.loads(json.dumps(doc, default=json_default)) == {"a": [0, 1, 2], "b": 0.5, "c": 7, "d": [1, 2],
                                                                 "e": True}
    with pytest.raises(TypeError, match="Path"):
        json.dumps({"p": Path("x")}, default=json_default)
    assert to_jsonable({"p": Path("x"), "s": {3}}, fallback=str) == {"p": "x", "s": [3]}


def test_benchmark_parser_and_json_ending(tmp_path):
    from benchmarks.common import bench_parser, write_json

    parser = bench_parser("Speed of something.\n\nMore text.")
    assert parser.description == "Speed of something."
    assert parser.parse_args([]).json is None
    out = tmp_path / "r.json"
    res = {"median": np.float64(1.5), "runs": np.array([1.0, 2.0])}
    assert write_json(res, str(out)) is res
    assert json.loads(out.read_text()) == {"median": 1.5, "runs": [1.0, 2.0]}
    assert write_json(res, None) is res


def test_argument_checks_take_real_numbers_only():
    from envs.validation import check_range, check_scalar, check_vector

    assert check_scalar("x", np.float32(0.5), 0, 1) == 0.5 and check_scalar("x", 1, 0, 1) == 1.0
    assert check_scalar("x", np.array(0.25), 0, 1) == 0.25
    for bad in ("0.1", True, np.bool_(False), 0.1 + 0j, np.complex128(0.1), None, [0.1], float("nan")):
        with pytest.raises(ValueError, match=r"^x must be (a )?finite"):
            check_scalar("x", bad, 0, 1)
    assert check_range("r", [0, 1], 0, 1) == (0.0, 1.0)
    for bad in (("0", "1"), (True, False), (0, 1j), (0, None), (0, 1, 2)):
        with pytest.raises(ValueError, match="^r"):
            check_range("r", bad, 0, 1)
    v = check_vector("v", [1, 2.5], (2,))
    assert v.dtype == np.float64 and v.tolist() == [1.0, 2.5]
    for bad, why in ((np.array([1j, 0]), "not complex numbers"), ([True, 0], "not booleans"),
                     (np.ones(2, dtype=bool), "not booleans"), (["1", "2"], "not strings"),
                     ([1, [2, 3]], "v must be"), ([1, 2, 3], r"got shape \(3,\)"),
                     ([1, float("inf")], "no NaN or inf")):
        with pytest.raises(ValueError, match=why):
            check_vector("v", bad, (2,))


def test_one_quaternion_formula_serves_the_scalar_and_vector_helpers():
    from envs.kinematics import rpy_from_quat, rpy_from_quats, yaw_from_quat

    rng = np.random.default_rng(0)
    q = rng.normal(size=(200, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[0] = (0.0, np.sqrt(0.5), 0.0, np.sqrt(0.5))     # pitch +90°: the clipped asin
    roll, pitch, yaw = rpy_from_quats(q)
    for i in range(len(q)):
        r, p_, y = rpy_from_quat(q[i])
        assert (r, p_, y) == pytest.approx((roll[i], pitch[i], yaw[i]), abs=1e-12)
        assert yaw_from_quat(q[i]) == y and yaw_from_quat(tuple(q[i])) == y
    assert pitch[0] == pytest.approx(np.pi / 2)
    # the oracle: scipy's intrinsic ZYX angles (yaw, pitch, roll), away from the gimbal lock
    from scipy.spatial.transform import Rotation

    oracle = Rotation.from_quat(q[1:]).as_euler("ZYX")[:, ::-1]
    wrapped = np.angle(np.exp(1j * (np.column_stack([roll, pitch, yaw])[1:] - oracle)))
    np.testing.assert_allclose(wrapped, 0.0, atol=1e-9)
