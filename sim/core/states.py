"""The 12-state of the 6-DOF model (Eqs. 4.1-4.12): its layout, names and file units, in one
place.

Inside, SI: earth-frame position X, Y, Z (m, z up), Euler angles φ, θ, ψ (rad), body velocities
u, v, w (m/s) and rates p, q, r (rad/s) -- Eq. 4.1's η = (X, Y, Z, φ, θ, ψ) then Eq. 4.7's
ν = (u, v, w, p, q, r).  In files and tables the angles are degrees; the column names carry the
unit.  Every module that indexes a state array takes its index from here (``state[IU]``, never
``state[6]``): ``sim.model.sixdof``'s compiled kernels too, which numba reads as constants.
Import-light (no numpy), so the CLI and the readers can use it.
"""

from __future__ import annotations

import math

STATE_NAMES = ("X", "Y", "Z", "phi", "theta", "psi", "u", "v", "w", "p", "q", "r")
STATE_UNITS = ("m", "m", "m", "rad", "rad", "rad", "m/s", "m/s", "m/s", "rad/s", "rad/s", "rad/s")
N_STATE = len(STATE_NAMES)
# the index of each component in a state array (module-level ints: numba constants)
IX, IY, IZ, IPHI, ITHETA, IPSI, IU, IV, IW, IP, IQ, IR = range(N_STATE)
POSITION = slice(IX, IZ + 1)      # X, Y, Z
ATTITUDE = slice(IPHI, IPSI + 1)  # φ, θ, ψ
VELOCITY = slice(IU, IW + 1)      # u, v, w
RATES = slice(IP, IR + 1)         # p, q, r
ANGULAR = frozenset({"phi", "theta", "psi", "p", "q", "r"})  # degrees (deg/s) in files
# column names in files (run CSV, teleop log, sweep table): the name with its file unit
STATE_COLUMNS = tuple(f"{name}_{unit}" for name, unit in zip(
    STATE_NAMES, ("m", "m", "m", "deg", "deg", "deg", "m_s", "m_s", "m_s", "deg_s", "deg_s",
                  "deg_s"), strict=True))
# SI -> file units, per component (a file value is the SI value times this): degrees for the
# angles and rates, 1 for the rest
STATE_FILE_SCALE = tuple(180.0 / math.pi if name in ANGULAR else 1.0 for name in STATE_NAMES)
