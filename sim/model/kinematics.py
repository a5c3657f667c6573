"""Fin-ray kinematics: Eqs. 3.1, 3.2 and 4.20, with the start ramp of Eq. 2.3.

Ray i of n per side (i = 1..n) sits at s_i = (i - 1)·fL/(n - 1) along the fin root and is
deflected from the flat position by

    θ_i(t) = θc + I(t)·Θ(s_i)·sin(2π K s_i − 2π N t),          (Eqs. 3.1, 4.20)
    Θ(s)   = asin[(1 − a (s/fL − 0.5)²)·sin θmax],  a = 0.905,  (Eq. 3.2)
    I(t)   = ½ − ½ cos(π t / T_ini) for t < T_ini, else 1,     (Eq. 2.3)

with K·fL = 1 on Model-4.  N > 0 sends the wave towards the tail (thrust forward), N < 0
reverses it, N = 0 is a flat fin (θ = θc).  The phase 2πK s_i depends only on K·fL, so no
fin length is needed.  Angles are in degrees at this module's edges because that is what the
board, the files and the operator speak; the trigonometry runs in radians.
"""

from __future__ import annotations

import numpy as np

from sim.core.commands import RAYS_PER_FIN
from sim.core.errors import InputError
from sim.model.envelope import CommandEnvelope

DEFAULT_RAYS = RAYS_PER_FIN  # Model-4's (sim.core.commands); another fin passes n_rays
DEFAULT_TAPER = 0.905


def ray_stations(n_rays: int = DEFAULT_RAYS) -> np.ndarray:
    """s_i / fL for the rays: 0, 1/(n−1), …, 1."""
    if n_rays < 2:
        raise InputError(f"a fin needs at least 2 rays, got {n_rays}")
    return np.linspace(0.0, 1.0, n_rays)


def amplitude_envelope_rad(
    s: np.ndarray | float, amplitude_deg: float, taper: float = DEFAULT_TAPER
) -> np.ndarray:
    """Θ(s) in radians (Eq. 3.2; Eq. 2.2's θm without the ramp) at stations ``s`` = position
    along the fin / fL (any array): θmax at mid-fin, smaller towards both ends.  The one
    place the envelope is written: the rays, the board and the CFD fin (``cfd.fin_motion``)
    all take it from here."""
    envelope = 1.0 - taper * (np.asarray(s, dtype=float) - 0.5) ** 2
    return np.arcsin(envelope * np.sin(np.radians(amplitude_deg)))


def ray_amplitudes_deg(
    amplitude_deg: float, n_rays: int = DEFAULT_RAYS, taper: float = DEFAULT_TAPER
) -> np.ndarray:
    """Θ(s_i) in degrees (Eq. 3.2) at the rays' stations."""
    return np.degrees(amplitude_envelope_rad(ray_stations(n_rays), amplitude_deg, taper))


def start_ramp(t: np.ndarray | float, ramp_s: float) -> np.ndarray:
    """I(t) of Eq. 2.3: a half-cosine from 0 to 1 over ``ramp_s`` seconds (1 if ramp_s = 0)."""
    t = np.asarray(t, dtype=float)
    if ramp_s <= 0.0:
        return np.ones_like(t)
    ramp = 0.5 - 0.5 * np.cos(np.pi * np.clip(t, 0.0, ramp_s) / ramp_s)
    return np.where(t >= ramp_s, 1.0, ramp)


def check_servo_range(amplitude_deg: float, center_deg: float, servo_range_deg: float) -> None:
    """Refuse a wave the servos cannot follow rather than clipping it silently (the limits
    are :mod:`sim.model.envelope`'s)."""

    problem = CommandEnvelope(servo_range_deg=servo_range_deg).wave_problem(
        "the", 0.0, amplitude_deg, center_deg)
    if problem:
        raise InputError(problem)


def ray_angles_deg(
    t: np.ndarray | float,
    freq_hz: float,
    amplitude_deg: float,
    center_deg: float = 0.0,
    wave_number_x_fin_length: float = 1.0,
    n_rays: int = DEFAULT_RAYS,
    taper: float = DEFAULT_TAPER,
    ramp_s: float = 0.0,
) -> np.ndarray:
    """Ray angles θ_i(t) in degrees; shape ``np.shape(t) + (n_rays,)``.

    ``t`` may be a scalar or any array of times (s); the result is vectorised over it.
    N = 0 means a flat fin (θ = θc), as the thesis defines it (§3.3.1), not a frozen wave.
    """
    t = np.asarray(t, dtype=float)
    s = ray_stations(n_rays)
    if freq_hz == 0.0:
        return np.broadcast_to(float(center_deg), t.shape + (n_rays,)).copy()
    amplitude = ray_amplitudes_deg(amplitude_deg, n_rays, taper)
    phase = 2.0 * np.pi * wave_number_x_fin_length * s - 2.0 * np.pi * freq_hz * t[..., None]
    ramp = start_ramp(t, ramp_s)[..., None]
    return center_deg + ramp * amplitude * np.sin(phase)
