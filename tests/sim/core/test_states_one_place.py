"""The array layouts come from one place (issue 27, item 4): the state's indices, size and file
units from ``sim.core.states``, a command's file columns from ``sim.core.commands.COMMAND_COLUMNS``, the
rays per fin from ``sim.core.commands.RAYS_PER_FIN``.  The source is read (AST) so that a new
``state[6]``, ``np.zeros(12)`` or ``= 17`` fails here, not in a reader's head."""

from __future__ import annotations

import ast
import math
from pathlib import Path

import sim.core.commands as commands
import sim.core.states as states

ROOT = Path(__file__).resolve().parents[3]
LIBRARIES = ("sim", "protocols", "squidctl")


def _sources():
    for package in LIBRARIES:
        for path in sorted((ROOT / package).rglob("*.py")):
            yield path, ast.parse(path.read_text(encoding="utf-8"), str(path))


def _name(node) -> str | None:
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        return node.attr
    return None


def test_indices_name_the_components():
    for name in states.STATE_NAMES:
        index = getattr(states, "I" + name.upper())
        assert states.STATE_NAMES[index] == name
    assert states.N_STATE == len(states.STATE_NAMES) == len(states.STATE_COLUMNS) == 12
    assert [states.STATE_NAMES[i] for i in range(12)[states.VELOCITY]] == ["u", "v", "w"]
    assert [states.STATE_NAMES[i] for i in range(12)[states.ATTITUDE]] == ["phi", "theta", "psi"]


def test_the_kernels_and_the_estimator_use_the_same_indices():
    import sim.model.estimation as estimation
    import sim.model.sixdof as sixdof

    for index in ("IX", "IY", "IZ", "IPHI", "ITHETA", "IPSI", "IU", "IV", "IW", "IP", "IQ", "IR"):
        assert getattr(sixdof, index) == getattr(estimation, index) == getattr(states, index)
    # none of them assigns its own (the kernels read sim.core.states's ints as constants)
    for module in (sixdof, estimation):
        tree = ast.parse(Path(module.__file__).read_text(encoding="utf-8"))
        assigned = {t.id for node in tree.body if isinstance(node, ast.Assign)
                    for target in node.targets
                    for t in (target.elts if isinstance(target, ast.Tuple) else [target])
                    if isinstance(t, ast.Name)}
        assert not assigned & {"IX", "IU", "IR", "N_STATE"}, module.__name__


def test_file_scale_is_degrees_exactly_for_the_angular_components():
    for name, scale in zip(states.STATE_NAMES, states.STATE_FILE_SCALE, strict=True):
        assert scale == (180.0 / math.pi if name in states.ANGULAR else 1.0)


def test_no_state_index_is_written_as_a_number():
    """``state[6]``, ``est.mean[2]``, ``est.valid(11)`` and ``np.zeros(12)`` nowhere in the
    libraries (``sim.core.states``'s names instead); arrays of other layouts are not state arrays."""
    found = []
    for path, tree in _sources():
        for node in ast.walk(tree):
            if isinstance(node, ast.Subscript) and isinstance(node.slice, ast.Constant) \
                    and isinstance(node.slice.value, int):
                name = _name(node.value) or ""
                if name in ("state", "mean", "_state", "x0") or name.endswith("_state"):
                    found.append(f"{path.relative_to(ROOT)}:{node.lineno} {name}[{node.slice.value}]")
            if isinstance(node, ast.Call) and _name(node.func) in ("zeros", "valid", "empty") \
                    and node.args and isinstance(node.args[0], ast.Constant) \
                    and node.args[0].value in (12, *range(12)) \
                    and (_name(node.func) == "valid" or node.args[0].value == 12):
                found.append(f"{path.relative_to(ROOT)}:{node.lineno} {_name(node.func)}"
                             f"({node.args[0].value})")
    assert not found, found


def test_command_columns_are_one_tuple():
    import sim.ident.flightlog as flightlog
    import sim.operator.realtime as realtime
    import sim.runs.scenario as scenario

    assert realtime.COMMAND_COLUMNS is commands.COMMAND_COLUMNS
    assert scenario.CSV_COMMAND_COLUMNS is commands.COMMAND_COLUMNS
    assert flightlog.COMMAND_COLUMNS + flightlog.OPTIONAL_COMMAND_COLUMNS == commands.COMMAND_COLUMNS
    # the kernels' command layout has the same order (radians there, degrees in files)
    import sim.model.sixdof as sixdof

    assert [c.replace("_rad", "_deg") for c in sixdof.COMMAND_NAMES] == list(commands.COMMAND_COLUMNS)


def test_ray_count_is_one_constant():
    import protocols.board.servos.calibration as calibration
    import protocols.wire.messages as m
    import sim.model.kinematics as kinematics
    from sim.model.params import load_preset

    assert commands.RAYS_PER_FIN == 17  # Model-4 (§2.3.2, Table 2.1)
    assert m.N_RAYS_PER_FIN == calibration.N_RAYS_PER_FIN == kinematics.DEFAULT_RAYS \
        == load_preset().rays_per_fin == commands.RAYS_PER_FIN
    assert len(calibration.OUTPUT_NAMES) == 2 * commands.RAYS_PER_FIN + 4
    literal = [f"{path.relative_to(ROOT)}:{node.lineno}" for path, tree in _sources()
               for node in ast.walk(tree)
               if isinstance(node, ast.Assign) and isinstance(node.value, ast.Constant)
               and node.value.value == 17 and path.name != "commands.py"]
    assert not literal, literal
