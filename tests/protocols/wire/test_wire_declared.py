"""The wire format is declared once: what the codec, the board and the conformance suite
know of the messages is derived from the bindings in protocols/wire/messages.py and the
dialect XML, and a message missing from one of them is an error, not a silent raw decode."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from protocols.board import core
from protocols.client import conformance
from protocols.wire import codec
from protocols.wire import dialect as dialect_module
from protocols.wire import messages as m


def test_every_message_of_squid_xml_is_bound_and_every_binding_is_in_the_dialect():
    names = set(m.BOUND.values())
    assert set(dialect_module.own_message_names()) <= names
    assert {codec.specs()[codec.id_of(cls)].bound for cls in m.BOUND} == set(m.BOUND)


def test_a_squid_message_without_a_dataclass_is_refused_at_first_use(monkeypatch):
    monkeypatch.setattr(dialect_module, "own_message_names",
                        lambda: ["SQUID_FIN_WAVE", "SQUID_NEW_THING"])
    with pytest.raises(RuntimeError, match="SQUID_NEW_THING with no dataclass"):
        codec._bind(dict(codec.specs()))


def test_a_controller_message_without_a_board_handler_fails_the_import_check(monkeypatch):
    @dataclass(frozen=True)
    class Unhandled:
        x: int = 0

    Unhandled.TO_BOARD, Unhandled.COMMAND = True, False
    monkeypatch.setitem(m.BOUND, Unhandled, "SQUID_UNHANDLED")
    with pytest.raises(TypeError, match="no handler for \\['Unhandled'\\]"):
        core._check_dispatch()


def test_the_controller_ids_are_the_bindings_the_board_dispatches():
    dispatched = (set(core.BoardCore.HANDLERS) | set(core.BoardCore.COMMANDS)) - {m.RawMessage}
    assert codec.CONTROLLER_IDS == {codec.id_of(cls) for cls in dispatched}
    assert codec.CONTROLLER_IDS == {0, 76, 111, 42100, 42101, 42102, 42103, 42104, 42107}
    assert set(m.COMMAND_TYPES) == {m.FinWaveSet, m.RaySetpoints, m.CaudalAngles, m.Trim}


def test_the_ids_and_constants_come_from_the_xml():
    mod = dialect_module.load()
    assert codec.MSG_FIN_WAVE == mod.MAVLINK_MSG_ID_SQUID_FIN_WAVE == 42100
    assert codec.MSG_BOARD_INFO == mod.MAVLINK_MSG_ID_SQUID_BOARD_INFO
    assert codec.MSG_COMMAND_LONG == mod.MAVLINK_MSG_ID_COMMAND_LONG == 76
    assert m.MAV_CMD_COMPONENT_ARM_DISARM == mod.MAV_CMD_COMPONENT_ARM_DISARM
    assert codec.MAV_CMD_REQUEST_MESSAGE == mod.MAV_CMD_REQUEST_MESSAGE
    with pytest.raises(AttributeError, match="no SQUID_NO_SUCH"):
        codec.MSG_NO_SUCH  # noqa: B018 - the lookup is the test


def test_every_bound_message_has_its_conformance_check():
    assert set(conformance.MESSAGE_CHECKS) == set(m.BOUND)
    steps = set(conformance.Suite.STEPS)
    assert all(step in steps for step in conformance.MESSAGE_CHECKS.values() if step)
    # the known gaps, no more: a new message names its step
    assert {c for c, step in conformance.MESSAGE_CHECKS.items() if step is None} == {
        m.SysStatus, m.Attitude, m.LocalPositionNed}
