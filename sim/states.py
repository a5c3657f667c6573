"""The 12-state of the 6-DOF model (Eqs. 4.1-4.12) and its names, in one place.

Inside, SI: earth-frame position X, Y, Z (m, z up), Euler angles φ, θ, ψ (rad), body velocities
u, v, w (m/s) and rates p, q, r (rad/s).  In files and tables the angles are degrees; the
column names carry the unit.  Import-light (no numpy), so the CLI and the readers can use it.
"""

from __future__ import annotations

STATE_NAMES = ("X", "Y", "Z", "phi", "theta", "psi", "u", "v", "w", "p", "q", "r")
STATE_UNITS = ("m", "m", "m", "rad", "rad", "rad", "m/s", "m/s", "m/s", "rad/s", "rad/s", "rad/s")
ANGULAR = frozenset({"phi", "theta", "psi", "p", "q", "r"})  # degrees (deg/s) in files
# column names in files (run CSV, teleop log, sweep table): the name with its file unit
STATE_COLUMNS = tuple(f"{name}_{unit}" for name, unit in zip(
    STATE_NAMES, ("m", "m", "m", "deg", "deg", "deg", "m_s", "m_s", "m_s", "deg_s", "deg_s",
                  "deg_s"), strict=True))
N_STATE = len(STATE_NAMES)
