"""The simulator's frames <-> MAVLink's NED/FRD frames (ATTITUDE, LOCAL_POSITION_NED).

The simulator (docs/design.md, sim.model.sixdof) uses a z-up space frame and a body frame with x
forward, y to port, z up; θ > 0 is nose down and r > 0 turns left.  MAVLink uses a z-down
world frame (NED: x north, y east, z down) and an FRD body (x forward, y right, z down).
The two are the same axes turned 180° about x, so:

    x_ned = X,  y_ned = −Y,  z_ned = −Z
    roll = φ,   pitch = −θ,  yaw = −ψ         (ZYX Euler angles, both frames)
    rollspeed = p, pitchspeed = −q, yawspeed = −r

LOCAL_POSITION_NED's velocity is the world velocity, R(φ, θ, ψ)·(u, v, w) with the ZYX
rotation R = Rz(ψ) Ry(θ) Rx(φ) of Eqs. 4.1-4.3, flipped into NED; the reverse takes the
transpose.  The simulator's "north" is its initial heading (ψ = 0).

The simulator's angles are unwrapped (a turn in place goes on past π); MAVLink's are in
[−π, π], so :func:`sim_to_ned` wraps them and a receiver that wants the multi-turn heading
unwraps yaw against its previous value (:func:`unwrap`, as BoardVehicle does).
"""

from __future__ import annotations

import math


def _rotation(phi: float, theta: float, psi: float):
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return ((cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf),
            (sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf),
            (-st, ct * sf, ct * cf))


def wrap(angle: float) -> float:
    """``angle`` in [−π, π)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def unwrap(angle: float, previous: float) -> float:
    """The value of ``angle`` (mod 2π) closest to ``previous``."""
    return previous + wrap(angle - previous)


def sim_to_ned(state) -> tuple[tuple, tuple]:
    """(roll, pitch, yaw, rollspeed, pitchspeed, yawspeed), (x, y, z, vx, vy, vz)."""
    x, y, z, phi, theta, psi, u, v, w, p, q, r = (float(s) for s in state)
    rot = _rotation(phi, theta, psi)
    vx = rot[0][0] * u + rot[0][1] * v + rot[0][2] * w
    vy = rot[1][0] * u + rot[1][1] * v + rot[1][2] * w
    vz = rot[2][0] * u + rot[2][1] * v + rot[2][2] * w
    return (wrap(phi), wrap(-theta), wrap(-psi), p, -q, -r), (x, -y, -z, vx, -vy, -vz)


def ned_to_sim(attitude, position) -> list[float]:
    """The 12-state (sim.model.sixdof.STATE_NAMES order) from ATTITUDE and LOCAL_POSITION_NED."""
    roll, pitch, yaw, rs, ps, ys = attitude
    xn, yn, zn, vxn, vyn, vzn = position
    phi, theta, psi = roll, -pitch, -yaw
    vx, vy, vz = vxn, -vyn, -vzn
    rot = _rotation(phi, theta, psi)
    u = rot[0][0] * vx + rot[1][0] * vy + rot[2][0] * vz
    v = rot[0][1] * vx + rot[1][1] * vy + rot[2][1] * vz
    w = rot[0][2] * vx + rot[1][2] * vy + rot[2][2] * vz
    return [xn, -yn, -zn, phi, theta, psi, u, v, w, rs, -ps, -ys]
