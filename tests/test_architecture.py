"""The house rules, read from the source (AST), so a new import that breaks them fails here:

* ``sim/`` is the ground floor: it imports nothing of ours but itself;
* ``cfd/`` and ``protocols/`` import ``sim/`` and nothing else of ours (not each other);
* no library imports ``squidctl/`` (the CLI sits on top);
* ``squidctl --help`` stays light: the CLI modules import no numba, scipy, numpy or pymavlink
  at module level (inside a command function is fine);
* inside ``sim/`` and ``protocols/``, wings (:data:`WINGS`): each imports only the wings on
  lower floors and itself, at module level only (no function-level import of our own modules:
  a lazy import hid the circles the wings removed); matplotlib only in ``sim/plots``, numba
  only in the modules that hold kernels, sockets only in ``protocols/links``.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
OURS = ("sim", "cfd", "protocols", "squidctl")
ALLOWED = {"sim": {"sim"}, "cfd": {"cfd", "sim"}, "protocols": {"protocols", "sim"},
           "squidctl": set(OURS)}
HEAVY = ("numba", "scipy", "numpy", "pymavlink", "matplotlib")


def _imports(path: Path, top_level_only: bool = False, root: Path = ROOT):
    """(line, module) of every import in ``path`` (a file under ``root``); relative imports
    resolved."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    for node in tree.body if top_level_only else ast.walk(tree):
        if isinstance(node, ast.Import | ast.ImportFrom):
            yield from _imports_of(node, path, root)


def _imports_of(node, path: Path, root: Path = ROOT):
    """(line, module) of one import statement of ``path``, a relative one resolved."""
    package = path.parent.relative_to(root).parts
    if isinstance(node, ast.Import):
        for alias in node.names:
            yield node.lineno, alias.name
    elif node.level:
        base = package[: len(package) - node.level + 1]
        yield node.lineno, ".".join(base + ((node.module,) if node.module else ()))
    elif node.module:
        yield node.lineno, node.module


def _files(package: str, root: Path = ROOT):
    return sorted((root / package).rglob("*.py"))


def room_violations(package: str, root: Path = ROOT) -> list[str]:
    """"FILE:LINE imports MODULE" for every import in ``root/package`` that the rules above
    forbid (``root``: our tree, or one a test builds)."""
    wrong = []
    for path in _files(package, root):
        for line, module in _imports(path, root=root):
            top = module.split(".")[0]
            if top in OURS and top not in ALLOWED[package]:
                wrong.append(f"{path.relative_to(root).as_posix()}:{line} imports {module}")
    return wrong


@pytest.mark.parametrize("package", OURS)
def test_imports_follow_the_rooms(package):
    wrong = room_violations(package)
    assert not wrong, "imports against the rules:\n" + "\n".join(wrong)


def test_the_cli_modules_import_nothing_heavy_at_start_up():
    """The modules ``squidctl --help`` loads: cli.py, _output.py and every group's module
    (the private helpers such as _teleop_live are imported inside commands)."""
    from squidctl.cli import SUBAPPS

    start_up = ["cli", "_output", "__init__"] + [module for module, *_ in SUBAPPS]
    heavy = []
    for path in [ROOT / "squidctl" / f"{name}.py" for name in start_up]:
        for line, module in _imports(path, top_level_only=True):
            if module.split(".")[0] in HEAVY:
                heavy.append(f"{path.relative_to(ROOT)}:{line} imports {module} at start-up")
    assert not heavy, "\n".join(heavy)


def test_the_rule_checker_sees_a_violation(tmp_path):
    """The checker itself, on a tree of its own under tmp_path (nothing is written into ours):
    a protocols module importing cfd is reported, at module level and inside a function, and
    its imports of sim and of itself (relative ones resolved) are not."""
    (tmp_path / "protocols" / "board").mkdir(parents=True)
    (tmp_path / "protocols" / "probe.py").write_text(
        "from cfd import grid\nfrom sim import params\nfrom . import codec\n\n\n"
        "def later():\n    import cfd.fins\n", encoding="utf-8")
    (tmp_path / "protocols" / "board" / "core.py").write_text(
        "from .. import messages\nfrom ..codec import Encoder\n", encoding="utf-8")
    assert room_violations("protocols", tmp_path) == [
        "protocols/probe.py:1 imports cfd", "protocols/probe.py:7 imports cfd.fins"]
    assert room_violations("sim", tmp_path) == []  # no sim/ there: nothing to report


SHARED_OPTIONS = ("--params", "--chart", "--target", "--baud", "--key", "--format")


def _hand_declared_options(source: str) -> list[tuple[int, str]]:
    """(line, name) of every ``typer.Option(..., "--NAME", ...)`` naming a shared option."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                and node.func.attr == "Option"):
            for arg in node.args:
                if isinstance(arg, ast.Constant) and arg.value in SHARED_OPTIONS:
                    found.append((node.lineno, arg.value))
    return found


def test_the_shared_cli_options_are_declared_once():
    """One CLI vocabulary: --params, --chart, --target, --baud, --key, --format come from
    squidctl/_options.py (same name, metavar and help everywhere), never by hand."""
    offenders = [f"{path.name}:{line} {name}"
                 for path in sorted((ROOT / "squidctl").glob("*.py")) if path.name != "_options.py"
                 for line, name in _hand_declared_options(path.read_text())]
    assert not offenders, offenders
    assert _hand_declared_options('import typer\nx = typer.Option(None, "--chart")\n') == [
        (2, "--chart")]


# -- every numba kernel has a plain-numpy reference and a test that they agree ------------------
# (docs/design.md §1).  One entry per entry point a test calls: "FILE::NAME" (NAME may be
# "Class.method") -> (its plain-numpy reference, the test comparing them).  A reference equal to
# the test is written inside that test (scipy/numpy expressions).  Every non-inline @njit
# function of sim/ and cfd/ must be an entry or reached from one through its calls (its
# helpers); inline="always" helpers are compiled into their callers and covered by them.
_T_CFD = "tests/cfd/test_kernel_references.py::"
_T_SIM = "tests/sim/runs/test_sweep_references.py::"
KERNEL_REFERENCES = {
    # cfd/kernels.py: the PISO step
    "cfd/kernels.py::fill_ghosts": (
        "cfd/kernels.py::fill_ghosts_np", _T_CFD + "test_fill_ghosts_equals_its_reference"),
    "cfd/kernels.py::gradient_walls": (
        "tests/cfd/test_body.py::_gradient_walls_np",
        "tests/cfd/test_body.py::test_gradient_walls_equals_numpy_reference"),
    "cfd/kernels.py::assemble_momentum": (
        "tests/cfd/test_solver.py::test_momentum_assembly_equals_numpy_operators_on_random_grid",
        "tests/cfd/test_solver.py::test_momentum_assembly_equals_numpy_operators_on_random_grid"),
    "cfd/kernels.py::rb_gauss_seidel": (
        "cfd/kernels.py::rb_gauss_seidel_np",
        _T_CFD + "test_one_colour_of_red_black_gauss_seidel_equals_its_reference"),
    "cfd/kernels.py::momentum_residual": (
        "cfd/kernels.py::momentum_residual_np",
        _T_CFD + "test_momentum_residual_equals_its_reference"),
    "cfd/kernels.py::compute_hbya": (
        "cfd/kernels.py::compute_hbya_np",
        _T_CFD + "test_compute_hbya_equals_its_reference_and_recovers_the_momentum_solution"),
    "cfd/kernels.py::pressure_coefficients": (
        "cfd/kernels.py::pressure_coefficients_np",
        _T_CFD + "test_pressure_coefficients_equal_their_reference"),
    "cfd/kernels.py::fix_boundary_flux": (
        "cfd/kernels.py::fix_boundary_flux_np",
        _T_CFD + "test_fix_boundary_flux_equals_its_reference"),
    "cfd/kernels.py::correct_flux": (
        "cfd/kernels.py::correct_flux_np", _T_CFD + "test_correct_flux_equals_its_reference"),
    "cfd/kernels.py::nonorthogonal_flux": (
        "cfd/kernels.py::nonorthogonal_flux_np",
        "tests/cfd/test_nonorthogonal.py::test_nonorthogonal_flux_equals_numpy_reference"),
    "cfd/kernels.py::correct_velocity": (
        "cfd/kernels.py::correct_velocity_np",
        _T_CFD + "test_correct_velocity_equals_its_reference"),
    "cfd/kernels.py::deferred_correction": (
        "tests/cfd/test_solver.py::_deferred_correction_np",
        "tests/cfd/test_solver.py::test_deferred_correction_equals_numpy_reference"),
    "cfd/kernels.py::zero_blocked": (
        "cfd/kernels.py::zero_blocked_np", _T_CFD + "test_zero_blocked_equals_its_reference"),
    # cfd/operators.py, cfd/metrics.py, cfd/grid.py
    **{f"cfd/operators.py::{name}_nb": (
        f"cfd/operators.py::{name}_np",
        "tests/cfd/test_metrics_operators.py::test_numba_kernels_equal_numpy_on_random_inputs")
       for name in ("face_flux", "divergence", "gradient", "convection", "laplacian")},
    "cfd/metrics.py::Geometry.update": (
        "cfd/metrics.py::Geometry.from_vertices",
        "tests/cfd/test_metrics_operators.py::"
        "test_geometry_update_in_place_equals_from_vertices_bit_for_bit"),
    "cfd/metrics.py::swept_interior": (
        "cfd/metrics.py::swept_volumes",
        "tests/cfd/test_metrics_operators.py::test_closed_cells_and_gcl_on_random_moving_grid"),
    "cfd/metrics.py::cell_volumes": (
        "cfd/metrics.py::volumes_from_faces",
        "tests/cfd/test_metrics_operators.py::"
        "test_cell_volumes_kernel_equals_the_numpy_volumes_bit_for_bit"),
    "cfd/grid.py::EllipticSmoother.smooth": (
        "cfd/grid.py::elliptic_residual_np",
        "tests/cfd/test_grid.py::test_numba_smoother_solves_the_numpy_reference_equations"),
    # cfd/pressure.py: the matrix, the multigrid and CG pieces (scipy.sparse in the tests)
    "cfd/pressure.py::PressureSolver.assemble": (
        _T_CFD + "_pressure_matrix_np", _T_CFD + "test_pressure_assembly_equals_its_reference"),
    **{f"cfd/pressure.py::{name}": (
        "tests/cfd/test_pressure.py::test_stencil_kernels_equal_their_references",
        "tests/cfd/test_pressure.py::test_stencil_kernels_equal_their_references")
       for name in ("_st_matvec_dot", "_st_gs_forward_zero_restrict", "_st_gs_backward")},
    **{f"cfd/pressure.py::{name}": (
        "tests/cfd/test_pressure.py::test_csr_and_vector_kernels_equal_their_references",
        "tests/cfd/test_pressure.py::test_csr_and_vector_kernels_equal_their_references")
       for name in ("_csr_gs_forward_zero_restrict", "_csr_gs_backward", "_prolong_add",
                    "_dense_matvec", "_spd_inverse", "_cg_update", "_cg_direction", "_dot")},
    # sim/model/sixdof.py: the model and its RK4
    "sim/model/sixdof.py::derivative": (
        "sim/model/sixdof.py::derivative_reference",
        "tests/sim/model/test_sixdof.py::test_compiled_derivative_equals_numpy_reference"),
    "sim/model/sixdof.py::fin_forces_into": (
        "sim/model/charts.py::FinChart.fin_forces",
        "tests/sim/model/test_sixdof.py::test_fin_forces_match_the_chart_module"),
    **{f"sim/model/sixdof.py::{name}": (
        "tests/sim/model/test_current.py::"
        "test_integrate_and_the_step_kernels_agree_with_and_without_a_current",
        "tests/sim/model/test_current.py::"
        "test_integrate_and_the_step_kernels_agree_with_and_without_a_current")
       for name in ("rk4_step", "integrate")},
    # sim/runs/sweep.py: batch runs and replays
    **{f"sim/runs/sweep.py::{name}": (
        "sim/runs/sweep.py::sweep_reference",
        _T_SIM + "test_run_summary_and_both_sweep_kernels_equal_the_numpy_reference")
       for name in ("sweep_kernel", "sweep_kernel_serial")},
    "sim/runs/sweep.py::run_summary": (
        "sim/runs/sweep.py::run_summary_reference",
        _T_SIM + "test_run_summary_and_both_sweep_kernels_equal_the_numpy_reference"),
    **{f"sim/runs/sweep.py::{name}": (
        "sim/runs/sweep.py::replay_reference",
        _T_SIM + "test_replay_segment_and_both_replay_kernels_equal_the_numpy_reference")
       for name in ("replay_kernel", "replay_kernel_serial")},
    "sim/runs/sweep.py::replay_segment": (
        "sim/runs/sweep.py::replay_segment_reference",
        _T_SIM + "test_replay_segment_and_both_replay_kernels_equal_the_numpy_reference"),
    "sim/ident/identify.py::_derivatives_along": (
        "sim/model/sixdof.py::derivative_reference",
        _T_SIM + "test_identify_derivatives_along_a_log_equal_the_numpy_reference"),
}
# Kernels with no plain-numpy reference yet, each with what tests it instead (not a
# reference): shrinking this is welcome, growing it is not.
WITHOUT_REFERENCE = {
    "cfd/pressure.py::_aggregate": "greedy aggregation of the AMG hierarchy: a graph "
    "algorithm, not an equation (any aggregation gives a valid preconditioner); the V-cycle "
    "built on it is held to its scipy reference and to being SPD in tests/cfd/test_pressure.py",
}


_BODIES: dict[Path, list] = {}


def _module_body(path: Path) -> list:
    """The top-level statements of a file, parsed once per session."""
    if path not in _BODIES:
        _BODIES[path] = ast.parse(path.read_text(encoding="utf-8"), str(path)).body
    return _BODIES[path]


def _njit_functions():
    """{"FILE::NAME": (node, inline)} of every @njit function in sim/ and cfd/."""
    found = {}
    for package in ("sim", "cfd"):
        for path in _files(package):
            for node in _module_body(path):
                if not isinstance(node, ast.FunctionDef):
                    continue
                for dec in node.decorator_list:
                    call = dec if isinstance(dec, ast.Call) else None
                    target = call.func if call else dec
                    name = target.attr if isinstance(target, ast.Attribute) else getattr(
                        target, "id", None)
                    if name == "njit":
                        inline = any(k.arg == "inline" and getattr(k.value, "value", None)
                                     == "always" for k in (call.keywords if call else []))
                        found[f"{path.relative_to(ROOT)}::{node.name}"] = (node, inline)
    return found


def _definition(target: str):
    """The ast.FunctionDef of "FILE::NAME" or "FILE::Class.method" (None if absent)."""
    file, _, name = target.partition("::")
    path = ROOT / file
    if not path.exists():
        return None
    body = _module_body(path)
    *owners, leaf = name.split(".")
    for owner in owners:
        body = next((n.body for n in body if isinstance(n, ast.ClassDef) and n.name == owner),
                    [])
    return next((n for n in body if isinstance(n, ast.FunctionDef) and n.name == leaf), None)


def _names_used(node) -> set[str]:
    """Every bare name and attribute name in a function's body (what it may call)."""
    return {n.id if isinstance(n, ast.Name) else n.attr for n in ast.walk(node)
            if isinstance(n, ast.Name | ast.Attribute)}


def test_every_numba_kernel_has_a_plain_numpy_reference_and_a_test():
    """The registry above is complete and true: every non-inline @njit function of sim/ and
    cfd/ is an entry, reached from one, or listed without a reference; every entry and test
    exists and the test calls the entry and its reference; a named reference is plain Python
    (no @njit) and calls none of the @njit functions."""
    kernels = _njit_functions()
    by_file: dict[str, dict[str, str]] = {}
    for key in kernels:
        file, _, name = key.partition("::")
        by_file.setdefault(file, {})[name] = key
    njit_names = {key.partition("::")[2] for key in kernels}
    problems, covered = [], set()
    for entry, (reference, test) in KERNEL_REFERENCES.items():
        node, test_node = _definition(entry), _definition(test)
        if node is None or test_node is None:
            problems.append(f"{entry}: {'entry' if node is None else test} not found")
            continue
        todo = [node]
        while todo:                                  # the njit functions the entry reaches
            for name in _names_used(todo.pop()) & by_file.get(entry.partition("::")[0], {}).keys():
                key = by_file[entry.partition("::")[0]][name]
                if key not in covered:
                    covered.add(key)
                    todo.append(kernels[key][0])
        covered.add(entry)
        tested = _names_used(test_node)
        leaf = entry.partition("::")[2].rpartition(".")[2]
        if leaf not in tested:
            problems.append(f"{test} does not call {leaf}")
        if reference != test:
            ref_node = _definition(reference)
            leaf = reference.partition("::")[2].rpartition(".")[2]
            if ref_node is None:
                problems.append(f"{entry}: reference {reference} not found")
            elif reference in kernels:
                problems.append(f"{entry}: reference {reference} is itself a numba kernel")
            elif _names_used(ref_node) & njit_names - {ref_node.name}:
                problems.append(f"{entry}: reference {reference} calls numba kernels "
                                f"{sorted(_names_used(ref_node) & njit_names)}")
            elif leaf not in tested:
                problems.append(f"{test} does not call the reference {leaf}")
    missing = sorted(key for key, (_, inline) in kernels.items()
                     if not inline and key not in covered and key not in WITHOUT_REFERENCE)
    stale = sorted(key for key in WITHOUT_REFERENCE if key in covered or key not in kernels)
    assert not problems, "\n".join(problems)
    assert not missing, "numba kernels with no reference in KERNEL_REFERENCES:\n" + "\n".join(
        missing)
    assert not stale, f"WITHOUT_REFERENCE names kernels that are covered or gone: {stale}"


def test_the_reference_checker_sees_a_kernel_without_one(monkeypatch):
    """The checker itself, on the registry only (nothing written into the tree): a kernel
    dropped from it and a reference that is itself a kernel are both reported."""
    monkeypatch.delitem(KERNEL_REFERENCES, "cfd/kernels.py::rb_gauss_seidel")
    with pytest.raises(AssertionError, match="cfd/kernels.py::rb_gauss_seidel"):
        test_every_numba_kernel_has_a_plain_numpy_reference_and_a_test()
    monkeypatch.setitem(KERNEL_REFERENCES, "cfd/kernels.py::rb_gauss_seidel", (
        "cfd/kernels.py::momentum_residual", _T_CFD + "test_momentum_residual_equals_its_reference"))
    with pytest.raises(AssertionError, match="is itself a numba kernel"):
        test_every_numba_kernel_has_a_plain_numpy_reference_and_a_test()


# The protocols modules that may open sockets: the links wing -- the client links, both
# registries' schemes, the conformance suite's second controller (tcp_exchange) and the
# board's TCP server (it accepts, refuses with BOARD_BUSY and watches the connection).
SOCKET_MODULES = {"protocols/links/transport.py", "protocols/links/board_server.py"}


def test_only_the_link_modules_import_socket():
    """Sockets in the links: no other protocols module imports ``socket`` (at module level or
    inside a function); a new ground-station or board link is a scheme in
    protocols/links/transport.py, not a socket of its own."""
    found = {path.relative_to(ROOT).as_posix(): line for path in _files("protocols")
             for line, module in _imports(path) if module.split(".")[0] == "socket"}
    assert set(found) <= SOCKET_MODULES, "socket imported outside the link modules: " + ", ".join(
        f"{path}:{line}" for path, line in sorted(found.items()) if path not in SOCKET_MODULES)
    assert SOCKET_MODULES <= set(found), f"stale SOCKET_MODULES: {sorted(SOCKET_MODULES - set(found))}"


# --- the wings of sim/ and protocols/ -----------------------------------------------------------
# floor of each wing (its package docstring says it): a wing imports its own modules and the
# wings on lower floors; two wings on one floor do not import each other
WINGS = {
    "sim": {"core": 0, "model": 1, "control": 2, "runs": 3, "ident": 4, "operator": 4,
            "plots": 5},
    "protocols": {"wire": 0, "links": 1, "board": 2, "client": 3, "ground": 4},
}
# the modules whose kernels are numba's (every @njit function is held to a numpy reference
# above); the rest of sim/ and protocols/ call them
NUMBA_MODULES = {"sim/model/sixdof.py", "sim/runs/sweep.py", "sim/ident/identify.py"}


def _wing(package: str, module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if parts[0] == package and len(parts) > 1 and parts[1] in WINGS[package] \
        else None


def wing_violations(package: str, root: Path = ROOT) -> list[str]:
    """"FILE:LINE WHY" for every import in ``root/package`` against the wings' rules."""
    wrong = []
    floors = WINGS[package]
    for path in _files(package, root):
        rel = path.relative_to(root).as_posix()
        parts = path.relative_to(root / package).parts
        if len(parts) < 2:  # the package's own __init__.py holds a docstring only
            body = ast.parse(path.read_text(encoding="utf-8")).body
            if path.name != "__init__.py" or len(body) > 1:
                wrong.append(f"{rel}:1 a module outside the wings")
            continue
        mine = parts[0]
        if mine not in floors:
            wrong.append(f"{rel}:1 in no wing (WINGS['{package}'])")
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"))
        top = {id(n) for n in tree.body}
        for node in ast.walk(tree):
            if not isinstance(node, ast.Import | ast.ImportFrom):
                continue
            for line, module in _imports_of(node, path, root):
                wing = _wing(package, module)
                if module.split(".")[0] in OURS and id(node) not in top:
                    wrong.append(f"{rel}:{line} imports {module} inside a function")
                if wing is not None and wing != mine and floors[wing] >= floors[mine]:
                    wrong.append(f"{rel}:{line} imports {module}: {wing} (floor {floors[wing]})"
                                 f" is not below {mine} (floor {floors[mine]})")
                head = module.split(".")[0]
                if head == "matplotlib" and not rel.startswith("sim/plots/"):
                    wrong.append(f"{rel}:{line} imports matplotlib outside sim/plots")
                if head == "numba" and rel not in NUMBA_MODULES:
                    wrong.append(f"{rel}:{line} imports numba outside NUMBA_MODULES")
    return wrong



@pytest.mark.parametrize("package", sorted(WINGS))
def test_each_wing_imports_only_the_wings_below_it(package):
    wrong = wing_violations(package)
    assert not wrong, "against the wings' rules:\n" + "\n".join(wrong)


def test_every_wing_is_a_package_that_says_what_it_holds():
    for package, floors in WINGS.items():
        assert {p.name for p in (ROOT / package).iterdir() if p.is_dir()
                and p.name != "__pycache__"} == set(floors), package
        for wing in floors:
            doc = ast.get_docstring(ast.parse((ROOT / package / wing / "__init__.py").read_text()))
            assert doc and f"Floor {floors[wing]}" in doc, f"{package}/{wing}/__init__.py"
    found = {path.relative_to(ROOT).as_posix() for package in WINGS for path in _files(package)
             for _, module in _imports(path) if module.split(".")[0] == "numba"}
    assert found == NUMBA_MODULES, f"numba is imported by {sorted(found)}"


def test_the_wing_checker_sees_each_kind_of_violation(tmp_path):
    """On a tree of its own under tmp_path: an upward import, a sideways one on the same floor,
    a function-level import of our own, matplotlib outside plots, numba outside the kernels'
    modules, and a module in no wing; a downward import and a lazy third-party one pass."""
    def put(rel, text):
        path = tmp_path / "sim" / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")

    put("__init__.py", '"""Doc."""\n')
    put("model/sixdof.py", "from sim.runs import braking\nfrom ..core import errors\n")
    put("ident/fit.py", "from sim.operator import realtime\n\n\ndef f():\n"
        "    from sim.core import errors\n    import scipy\n")
    put("core/draw.py", "import numba\n\n\ndef g():\n    import matplotlib\n")
    put("stray.py", "")
    assert wing_violations("sim", tmp_path) == [
        "sim/core/draw.py:1 imports numba outside NUMBA_MODULES",
        "sim/core/draw.py:5 imports matplotlib outside sim/plots",
        "sim/ident/fit.py:1 imports sim.operator: operator (floor 4) is not below ident "
        "(floor 4)",
        "sim/ident/fit.py:5 imports sim.core inside a function",
        "sim/model/sixdof.py:1 imports sim.runs: runs (floor 3) is not below model (floor 1)",
        "sim/stray.py:1 a module outside the wings",
    ]
