"""Command schedules run on any vehicle backend (``protocols.vehicle.connect``): the same
schedule on ``sim``, ``loop://``, a TCP emulator or the real board.

:func:`brake_run` is Chapter 3's braking test as a schedule: from rest, run up at the start
frequency until steady, then brake (reversed wave, both fins for translational; for
rotational the turn-in-place wave +N right / −N left, braked with the mirror image) until
the motion stops.  On a lockstep target (the emulator) the model steps exactly as in-process;
this is what ``squidctl brake --target URL`` can call (docs/notes/protocol.md).
"""

from __future__ import annotations

from dataclasses import dataclass

from sim.commands import FinCommand
from sim.errors import InputError

IX, IPSI, IU, IR = 0, 5, 6, 11


@dataclass(frozen=True)
class BrakeResult:
    motion: str
    start_freq_hz: float
    brake_freq_hz: float
    steady: float            # u (m/s) or r (rad/s) at the start of braking
    stop_time_s: float
    travel: float            # distance (m) or heading change (rad) while braking
    run_up_s: float


def brake_run(vehicle, motion: str = "translational", start_freq_hz: float = 1.0,
              brake_freq_hz: float = 1.0, amplitude_deg: float = 45.0,
              max_run_up_s: float = 60.0, max_brake_s: float = 30.0,
              steady_tol: float = 1e-5) -> BrakeResult:
    """Run one braking test on ``vehicle``; the stop is interpolated inside the last step."""
    if motion not in ("translational", "rotational"):
        raise InputError(f"motion must be translational or rotational, got {motion!r}")
    if brake_freq_hz <= 0 or start_freq_hz <= 0:
        raise InputError("start and brake frequencies must be > 0 Hz")
    turn = motion == "rotational"
    index = IR if turn else IU
    dt = vehicle.dt
    if turn:
        start = FinCommand.differential(start_freq_hz, -start_freq_hz, amplitude_deg)
        brake = FinCommand.differential(-brake_freq_hz, brake_freq_hz, amplitude_deg)
    else:
        start = FinCommand.both(start_freq_hz, amplitude_deg)
        brake = FinCommand.both(-brake_freq_hz, amplitude_deg)
    vehicle.reboot()
    if not vehicle.arm():
        raise InputError("the vehicle refused to arm")
    vehicle.set_command(start)
    chunk = max(1, int(round(1.0 / dt)))  # check steadiness once a model second
    state = vehicle.advance(chunk)
    run_up = chunk
    while run_up * dt < max_run_up_s:
        previous = state[index]
        state = vehicle.advance(chunk)
        run_up += chunk
        if abs(state[index] - previous) < steady_tol * max(abs(state[index]), 1e-9):
            break
    steady = float(state[index])
    if abs(steady) < 1e-9:
        raise InputError("the vehicle did not move during the run-up")
    sign = 1.0 if steady > 0 else -1.0
    x0 = float(state[IPSI] if turn else state[IX])
    vehicle.set_command(brake)
    steps = 0
    prev = state
    while steps * dt < max_brake_s:
        state = vehicle.advance(1)
        steps += 1
        if sign * state[index] <= 0.0:
            # linear interpolation between the last two steps for the zero crossing
            a, b = sign * prev[index], sign * state[index]
            frac = a / (a - b) if a != b else 1.0
            pos_prev = prev[IPSI] if turn else prev[IX]
            pos_now = state[IPSI] if turn else state[IX]
            travel = float(pos_prev + frac * (pos_now - pos_prev) - x0)
            vehicle.set_command(start.flat())
            return BrakeResult(motion, start_freq_hz, brake_freq_hz, steady,
                               (steps - 1 + frac) * dt, travel, run_up * dt)
        prev = state
    raise InputError(f"the vehicle did not stop within {max_brake_s:g} s of braking")
