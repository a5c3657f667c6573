"""One vehicle interface at each level (issue 27, item 3): the link-level
``protocols.client.vehicle.Vehicle`` (its clock, its in-process model, its servos, what it measures,
arming) implemented whole by ``SimVehicle`` and ``BoardVehicle``, and the session-level
``sim.operator.realtime.SessionVehicle`` implemented by ``protocols.ground.operator.SteppedVehicle`` and, for a
bare ``sim.model.sixdof.Simulator``, ``sim.operator.realtime.ModelVehicle`` -- so no caller asks which class a
vehicle is (a ``kind`` string) or reaches for a member it may not have (getattr/hasattr)."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

from protocols.board.emulator import BoardEmulator
from protocols.client.vehicle import BoardVehicle, Clock, SimVehicle, Vehicle, connect
from protocols.ground.operator import SteppedVehicle
from protocols.links.transport import LoopPair
from protocols.wire import messages as m
from sim.core.commands import FinCommand
from sim.core.errors import InputError
from sim.core.states import IU
from sim.model.params import load_preset
from sim.model.sixdof import Simulator
from sim.operator.controls import OperatorControls
from sim.operator.realtime import ModelVehicle, OperatorSession, SessionVehicle, as_session_vehicle

ROOT = Path(__file__).resolve().parents[3]


def _protocol_members(protocol) -> set[str]:
    return {name for name in vars(protocol) if not name.startswith("_")} \
        | set(getattr(protocol, "__annotations__", {}))


def test_the_in_process_model_answers_every_member():
    v = SimVehicle(dt=0.01)
    assert isinstance(v, Vehicle)
    missing = [name for name in _protocol_members(Vehicle) if not hasattr(v, name)]
    assert not missing
    assert v.clock() is Clock.STEPPED and v.clock().steppable
    assert isinstance(v.model, Simulator) and v.has_servos is False
    v.arm()
    v.set_command(FinCommand.both(1.0))
    v.keepalive()
    state = v.advance(10)
    np.testing.assert_array_equal(state, v.model.state)
    assert state[IU] > 0 and v.time == pytest.approx(0.1)
    assert v.board_time_now() == v.time
    assert v.estimate().all_known and v.servo_health() == (True, True)
    with pytest.raises(InputError, match="no servos"):
        v.set_ray_setpoints(m.RaySetpoints(tuple([0] * m.N_SERVOS)))


def test_a_board_client_has_no_in_process_model_and_tells_its_clock():
    with connect("loop://") as v:  # the emulator in this process, behind a wire
        assert isinstance(v, Vehicle)
        assert v.model is None and v.has_servos is True
        assert v.clock() is Clock.LOCKSTEP
    pair = LoopPair()
    board = BoardEmulator(pair.b, lockstep=False, physics=False).start()  # as the firmware
    v = BoardVehicle(pair.a, timeout_s=1.0)
    try:
        assert v.clock() is Clock.OWN and not v.clock().steppable
        with pytest.raises(InputError, match="own clock"):
            v.advance(1)
    finally:
        v.close()
        board.stop()
        pair.close()


def test_no_vehicle_class_carries_a_kind():
    for cls in (Vehicle, SimVehicle, BoardVehicle):
        assert not hasattr(cls, "kind") and "kind" not in getattr(cls, "__annotations__", {})


def test_the_session_drives_one_protocol():
    params = load_preset()
    stepped = SteppedVehicle(SimVehicle(params, dt=0.01), params)
    try:
        assert isinstance(stepped, SessionVehicle)
        assert as_session_vehicle(stepped) is stepped
        assert stepped.in_process and stepped.target == "sim" and stepped.lockstep
    finally:
        stepped.safe_stop()
    with connect("loop://", params=params) as board:
        over_wire = SteppedVehicle(board, params)
        assert isinstance(over_wire, SessionVehicle)
        assert not over_wire.in_process and over_wire.target == "board" and over_wire.lockstep
    model = Simulator(dt=0.01)
    wrapped = as_session_vehicle(model)
    assert isinstance(wrapped, ModelVehicle) and isinstance(wrapped, SessionVehicle)
    assert wrapped.model is model and wrapped.link_state() is None
    assert wrapped.prearm_failure(10.5, 1) is None and wrapped.set_armed(True) is True


def test_a_bare_model_steps_as_it_always_did():
    """A session over a bare Simulator (through ModelVehicle) gives the model's own states,
    and its summary has no link."""
    from sim.operator.realtime import run_scripted, session_summary

    session = OperatorSession(Simulator(dt=0.01), OperatorControls())
    assert isinstance(session.vehicle, ModelVehicle)
    states = []
    run_scripted(session, [(0.0, "m"), (0.0, "w"), (0.0, "w")], 1.0,
                 on_step=lambda s: states.append(s.state.copy()))
    reference = Simulator(dt=0.01)
    controls = OperatorControls()
    controls.press("m", 0.0)
    controls.press("w", 0.0)
    controls.press("w", 0.0)
    expected = [reference.step(controls.command()).copy() for _ in range(len(states))]
    assert session.ever_armed and len(states) == 100
    np.testing.assert_array_equal(np.array(states), np.array(expected))
    summary = session_summary(session, 1.0)
    assert summary["target"] == "sim" and "link" not in summary


def test_no_caller_reaches_sideways_into_a_vehicle():
    """No ``getattr``/``hasattr`` on a vehicle and no ``.kind`` of one, anywhere in the
    libraries and the CLI: what a caller needs is a member of the protocol."""
    found = []
    for package in ("sim", "protocols", "squidctl"):
        for path in sorted((ROOT / package).rglob("*.py")):
            tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
            for node in ast.walk(tree):
                if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) \
                        and node.func.id in ("getattr", "hasattr") and node.args:
                    target = ast.unparse(node.args[0])
                    if target in ("vehicle", "self.vehicle", "v", "session.vehicle"):
                        found.append(f"{path.relative_to(ROOT)}:{node.lineno} {ast.unparse(node)}")
                if isinstance(node, ast.Attribute) and node.attr in ("kind", "sim") \
                        and ast.unparse(node.value) in ("vehicle", "self.vehicle", "v", "target"):
                    found.append(f"{path.relative_to(ROOT)}:{node.lineno} {ast.unparse(node)}")
    assert not found, found
