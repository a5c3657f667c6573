"""The 6-DOF maneuvering model of Model-4 (thesis Chapter 4, Eqs. 4.1-4.26).

State (SI, body frame with origin at the centre of gravity, x forward, y to port, z up; the
right fin is at y < 0, r > 0 turns left, θ > 0 is nose down, φ > 0 lifts the port side)::

    state = (X, Y, Z, φ, θ, ψ, u, v, w, p, q, r)       m, m, m, rad, rad, rad, m/s ..., rad/s

Command vector (:func:`pack_command`)::

    (N_r, θmax_r, θc_r, N_l, θmax_l, θc_l, ang, BG)    Hz, rad, rad, Hz, rad, rad, rad, m

What is computed, equation by equation:

* Kinematics, Eqs. 4.1-4.6 (ZYX Euler angles; they hold unchanged for this z-up frame).
* Rigid-body + added-mass dynamics, Eqs. 4.7-4.12 (Table 4.1 masses and inertias).
* Fin forces, Eqs. 4.20-4.25 through the fin chart (``sim.model.charts``): local advance
  J_S = (u ± (bB/2 + fB) r)/(N_S fL) (Eq. 4.21, + right fin), thrust
  f_xp = ρ Kx N|N| fL⁴ (Eq. 4.23 corrected to N|N| as Eq. 3.12, so a reversed wave brakes),
  lateral f_yp = ρ Ky N² fL⁴ (Eq. 4.25 as printed; reversing the wave does not flip it).
* Forces and moments, Eqs. 4.13-4.19, with these corrections (docs/design.md, errata):

  - yaw damping is C_ψ (Eq. 4.26), not the C_Mx printed in Eq. 4.18;
  - the thrust lever is bB/2 + fB (Eqs. 4.18/4.21), ``VehicleParams.fin_lever_arm_m``;
  - the roll moment of the fins' vertical forces is derived from where they act: the right
    fin's vertical force F_z,r acts at y = −bB/2, the left fin's at y = +bB/2, so
    T_x = (bB/2)·(F_z,l − F_z,r).  Eq. 4.16 prints the opposite sign, which in this frame
    would roll the vehicle towards the fin that pushes up;
  - the caudal fin's induced drag, printed "−|F_tail|·tan(ang)" in Eq. 4.13, is taken as
    −sign(u)·|F_tail|·|tan(ang)|: it opposes the motion for either sign of the caudal angle
    (as printed, a negative angle would push the vehicle forward);
  - the tail lift of Eq. 4.19 has u²·atan(w/u) → 0 as u → 0; u = 0 gives F_tail = 0.

* BG restoring moments −BG·M·g·sin φ and −BG·M·g·sin θ as printed in Eqs. 4.16-4.17.
* Ocean current (not in the thesis; ``sim.model.current``): the water moves at V_c (earth frame),
  written into the parameter vector by :func:`set_current`.  The fin charts (J), drag, the
  C_yuv/C_zuw lift and the tail lift use the relative velocity ν_r = ν − Rᵀ V_c; Eqs.
  4.7-4.9 become M ν̇_r + ω × (M ν_r) = F(ν_r) (uniform current, Fossen 2011 §10.3) with
  ν̇ = ν̇_r − ω × ν_c + Rᵀ dV_c/dt; the kinematics use ν.  With zero current the kernels take
  the code path of the model without it, so every earlier result is unchanged to the bit.
* C_yuv and C_zuw (Eqs. 4.14, 4.15, 4.17, 4.18) have no thesis values; their values and
  sources come from the parameter set (``squidctl sim calibrate``).

Every coefficient comes from :class:`sim.model.params.VehicleParams` and :class:`sim.model.charts.FinChart`
through :func:`pack_params`; the kernels only see flat float arrays so numba can compile them.

The model is pure: :func:`derivative` returns dstate/dt and never integrates or mutates its
inputs.  :func:`rk4_step` is the thesis's fixed-step 4th-order Runge-Kutta (§4.3.1), separate
from the model.  The hot loops hold one command over many steps, so what depends only on the
command (fin force factors, centre/caudal trigonometry, reciprocal masses) is computed once by
:func:`prepare_command` and the ``*_prepared`` kernels reuse it.  :func:`derivative_reference` is a plain-numpy transcription of the same
equations, tested equal to the compiled kernel.  :class:`Simulator` is the stable, stepping
API other components (board emulator, teleop) build on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from sim.core.commands import FinCommand
from sim.core.errors import InputError

# the state layout is sim.core.states's (IX ... IR), one place for every module; numba compiles
# those module-level ints into the kernels as constants, as it did when they were assigned here
# (benchmarks/sim_step.py --against: no slower).  Re-exported: kernels' callers write sixdof.IU
from sim.core.states import (  # noqa: F401
    IP,
    IPHI,
    IPSI,
    IQ,
    IR,
    ITHETA,
    IU,
    IV,
    IW,
    IX,
    IY,
    IZ,
    N_STATE,
    STATE_NAMES,
)
from sim.model.charts import FinChart, load_chart
from sim.model.current import OceanCurrent, parse_current
from sim.model.params import VehicleParams, load_preset

# --- command layout -----------------------------------------------------------------------
COMMAND_NAMES = ("right_freq_hz", "right_amplitude_rad", "right_center_rad",
                 "left_freq_hz", "left_amplitude_rad", "left_center_rad",
                 "caudal_rad", "bg_m")
N_COMMAND = 8
C_NR, C_AMP_R, C_CEN_R, C_NL, C_AMP_L, C_CEN_L, C_CAUDAL, C_BG = range(N_COMMAND)

# --- parameter layout ---------------------------------------------------------------------
MAX_POLY = 8  # chart polynomial coefficients per direction (degree ≤ 7)
_PARAM_FIELDS = (
    "mass", "mass_x", "mass_y", "mass_z",                # M + M_x, M + M_y, M + M_z
    "inertia_x", "inertia_y", "inertia_z",               # I + J about x, y, z
    "density", "gravity",
    "drag_x", "drag_y", "drag_z",                        # Cx, Cy, Cz
    "damp_roll", "damp_pitch", "damp_yaw",               # Cφ, Cθ, Cψ
    "lift_yuv", "lift_zuw",                              # C_yuv, C_zuw
    "tail_lift", "yaw_lift_arm",                         # 0.161 (Eq. 4.19), 0.2·bL (Eq. 4.18)
    "tail_arm",                                          # bL/2 + tL/4 (Eq. 4.17)
    "zuw_pitch_arm",                                     # bL/4 (Eq. 4.17)
    "thrust_arm",                                        # bB/2 + fB (Eqs. 4.18, 4.21)
    "roll_arm",                                          # bB/2 (Eq. 4.16)
    "fin_length",
    "kx_scale", "ky_scale", "theta_ref", "theta_exponent",
    "kx_count", "ky_count",
)
P = {name: i for i, name in enumerate(_PARAM_FIELDS)}
P_KX0 = len(_PARAM_FIELDS)
P_KY0 = P_KX0 + MAX_POLY
# Ocean current (earth frame, z up) and its rate of change, written by :func:`set_current`,
# not by :func:`pack_params` (the current is the water's, not the vehicle's): a flag that
# makes zero current run exactly the code path (and the numbers) of the model without it.
P_CURRENT_ON = P_KY0 + MAX_POLY
P_CURRENT0 = P_CURRENT_ON + 1  # V_c: 3 floats, m/s
P_CURRENT_RATE0 = P_CURRENT0 + 3  # dV_c/dt: 3 floats, m/s²
N_PARAM = P_CURRENT_RATE0 + 3

(P_MASS, P_MASS_X, P_MASS_Y, P_MASS_Z, P_INERTIA_X, P_INERTIA_Y, P_INERTIA_Z, P_RHO, P_G,
 P_CX, P_CY, P_CZ, P_CROLL, P_CPITCH, P_CYAW, P_CYUV, P_CZUW, P_TAIL_LIFT, P_YAW_LIFT_ARM,
 P_TAIL_ARM, P_ZUW_ARM, P_THRUST_ARM, P_ROLL_ARM, P_FL, P_KX_SCALE, P_KY_SCALE, P_THETA_REF,
 P_THETA_EXP, P_KX_N, P_KY_N) = range(len(_PARAM_FIELDS))

RAD2DEG = 180.0 / math.pi  # Eq. 4.19 is written in degrees


def pack_params(params: VehicleParams | None = None, chart: FinChart | str = "ch4") -> np.ndarray:
    """Every coefficient the kernels need, as a flat float64 array (layout: ``P_*``)."""
    params = load_preset() if params is None else params
    chart = load_chart(chart) if isinstance(chart, str) else chart
    if len(chart.kx) > MAX_POLY or len(chart.ky) > MAX_POLY:

        raise InputError(f"chart {chart.name}: polynomials of degree > {MAX_POLY - 1} are not supported")
    p = np.zeros(N_PARAM)
    m = params.mass_kg
    p[P_MASS] = m
    p[P_MASS_X] = m + params.added_mass_x_kg
    p[P_MASS_Y] = m + params.added_mass_y_kg
    p[P_MASS_Z] = m + params.added_mass_z_kg
    p[P_INERTIA_X] = params.inertia_xx_kg_m2 + params.added_inertia_xx_kg_m2
    p[P_INERTIA_Y] = params.inertia_yy_kg_m2 + params.added_inertia_yy_kg_m2
    p[P_INERTIA_Z] = params.inertia_zz_kg_m2 + params.added_inertia_zz_kg_m2
    p[P_RHO] = params.density_kg_m3
    p[P_G] = params.gravity_m_s2
    p[P_CX] = params.drag_x_kg_m
    p[P_CY] = params.drag_y_kg_m
    p[P_CZ] = params.drag_z_kg_m
    p[P_CROLL] = params.roll_damping_kg_m2
    p[P_CPITCH] = params.pitch_damping_kg_m2
    p[P_CYAW] = params.yaw_damping_kg_m2
    p[P_CYUV] = params.lift_yuv_kg_m
    p[P_CZUW] = params.lift_zuw_kg_m
    p[P_TAIL_LIFT] = params.tail_lift_kg_m_deg
    p[P_YAW_LIFT_ARM] = params.yaw_lift_arm_body_lengths * params.body_length_m
    p[P_TAIL_ARM] = params.body_length_m / 2 + params.tail_length_m / 4  # Eq. 4.17
    p[P_ZUW_ARM] = params.body_length_m / 4  # Eq. 4.17
    p[P_THRUST_ARM] = params.fin_lever_arm_m
    p[P_ROLL_ARM] = params.body_breadth_m / 2  # Eq. 4.16
    p[P_FL] = params.fin_length_m
    p[P_KX_SCALE] = chart.kx_scale
    p[P_KY_SCALE] = chart.ky_scale
    p[P_THETA_REF] = math.radians(chart.theta_ref_deg)
    p[P_THETA_EXP] = chart.theta_exponent
    p[P_KX_N] = len(chart.kx)
    p[P_KY_N] = len(chart.ky)
    p[P_KX0:P_KX0 + len(chart.kx)] = chart.kx
    p[P_KY0:P_KY0 + len(chart.ky)] = chart.ky
    return p


def set_current(p: np.ndarray, velocity=(0.0, 0.0, 0.0), rate=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Write the ocean current into a packed parameter vector (in place; returns ``p``).

    ``velocity`` is the water's velocity V_c in the earth frame (x, y, z up; m/s), ``rate`` its
    time derivative (m/s²; 0 for a constant current).  A zero velocity and rate clear the flag,
    so the kernels take the no-current path and give the same numbers as before currents
    existed."""
    vel = np.asarray(velocity, dtype=float).reshape(3)
    acc = np.asarray(rate, dtype=float).reshape(3)
    if not (np.all(np.isfinite(vel)) and np.all(np.isfinite(acc))):

        raise InputError(f"an ocean current must be finite, got {vel.tolist()} m/s")
    p[P_CURRENT0:P_CURRENT0 + 3] = vel
    p[P_CURRENT_RATE0:P_CURRENT_RATE0 + 3] = acc
    p[P_CURRENT_ON] = 1.0 if (np.any(vel != 0.0) or np.any(acc != 0.0)) else 0.0
    return p


def pack_command(command: FinCommand, params: VehicleParams | None = None,
                 out: np.ndarray | None = None) -> np.ndarray:
    """A :class:`FinCommand` as the kernels' float64 vector (layout: ``C_*``, radians).

    ``command.bg_m`` of None means "keep the vehicle's BG" (``params.bg_m``).  The fin charts
    hold for the vehicle's wave number K·fL (1 on Model-4, Eq. 3.1), so a command with another
    wave number is refused rather than simulated with the wrong chart."""

    params = load_preset() if params is None else params
    for side, wave in (("right", command.right), ("left", command.left)):
        if abs(wave.wave_number - params.wave_number_x_fin_length) > 1e-12:
            raise InputError(
                f"{side} fin: K·fL = {wave.wave_number:g}, but the fin charts are for K·fL = "
                f"{params.wave_number_x_fin_length:g} (Eq. 3.1)")
    if command.bg_m is not None and not (math.isfinite(command.bg_m) and command.bg_m >= 0):
        raise InputError(f"BG set-point must be a finite number >= 0 m, got {command.bg_m!r}")
    vec = np.empty(N_COMMAND) if out is None else out
    vec[C_NR] = command.right.freq_hz
    vec[C_AMP_R] = math.radians(command.right.amplitude_deg)
    vec[C_CEN_R] = math.radians(command.right.center_deg)
    vec[C_NL] = command.left.freq_hz
    vec[C_AMP_L] = math.radians(command.left.amplitude_deg)
    vec[C_CEN_L] = math.radians(command.left.center_deg)
    vec[C_CAUDAL] = math.radians(command.caudal_deg)
    vec[C_BG] = params.bg_m if command.bg_m is None else command.bg_m
    return vec


# --- compiled model -----------------------------------------------------------------------
# The kernels use numpy's error model: a division by zero gives inf/nan as the numpy
# reference does, instead of Python's ZeroDivisionError, whose check on every division costs
# a branch per operation on the hot path.
_KERNEL = dict(cache=True, error_model="numpy")

# Everything in the derivative that depends on the command and the parameters only, computed
# once per step (or once per segment in :func:`integrate`) rather than in each of RK4's four
# derivative evaluations: the fins' force factors and the trigonometry of the centre and
# caudal angles.  Layout of the "prepared command" vector:
(Q_FX_R, Q_FY_R, Q_INV_NFL_R, Q_FX_L, Q_FY_L, Q_INV_NFL_L, Q_SIN_CEN_R, Q_COS_CEN_R,
 Q_SIN_CEN_L, Q_COS_CEN_L, Q_ABS_TAN_CAUDAL, Q_CAUDAL, Q_BG_MG,
 Q_INV_MX, Q_INV_MY, Q_INV_MZ, Q_INV_IX, Q_INV_IY, Q_INV_IZ) = range(19)
N_PREPARED = 19


@njit(inline="always", **_KERNEL)
def _polyval(p, first, count, x):
    acc = 0.0
    for k in range(int(count)):
        acc = acc * x + p[first + k]
    return acc


@njit(inline="always", **_KERNEL)
def _fin_factors(n, amp, side, p):
    """Chart-independent factors of one fin's forces (Eqs. 4.21-4.25): ``(a_x, a_y, 1/(N fL))``
    with f_xp = a_x·Kx(J), f_yp = a_y·Ky(J), J = u_local/(N fL).  ``side`` +1 right, −1 left
    (Eq. 4.24).  A flat fin (N = 0) makes no force (§3.3.1): all three are 0."""
    if n == 0.0:
        return 0.0, 0.0, 0.0
    fl = p[P_FL]
    ratio = amp / p[P_THETA_REF]
    # (θm/30)² of Eqs. 4.22, 4.24; the square without pow() when the exponent is 2
    amp_scale = ratio * ratio if p[P_THETA_EXP] == 2.0 else ratio ** p[P_THETA_EXP]
    scale = p[P_RHO] * (fl * fl) * (fl * fl) * amp_scale
    # thrust with N|N| (Eq. 4.23 corrected as Eq. 3.12); lateral N² (Eq. 4.25)
    return (scale * p[P_KX_SCALE] * n * abs(n), side * scale * p[P_KY_SCALE] * n * n,
            1.0 / (n * fl))


@njit(**_KERNEL)
def prepare_command(command, p, prep):
    """The command-only quantities of the derivative into ``prep`` (``N_PREPARED`` floats)."""
    prep[Q_FX_R], prep[Q_FY_R], prep[Q_INV_NFL_R] = _fin_factors(
        command[C_NR], command[C_AMP_R], 1.0, p)
    prep[Q_FX_L], prep[Q_FY_L], prep[Q_INV_NFL_L] = _fin_factors(
        command[C_NL], command[C_AMP_L], -1.0, p)
    # Eq. 4.15 turns the lateral force by the centre angle: vertical part sin(−θc)
    prep[Q_SIN_CEN_R] = math.sin(-command[C_CEN_R])
    prep[Q_COS_CEN_R] = math.cos(command[C_CEN_R])
    prep[Q_SIN_CEN_L] = math.sin(-command[C_CEN_L])
    prep[Q_COS_CEN_L] = math.cos(command[C_CEN_L])
    prep[Q_ABS_TAN_CAUDAL] = abs(math.tan(command[C_CAUDAL]))
    prep[Q_CAUDAL] = command[C_CAUDAL]
    prep[Q_BG_MG] = command[C_BG] * p[P_MASS] * p[P_G]
    # Eqs. 4.7-4.12 divide by the masses and inertias: multiply by reciprocals instead
    prep[Q_INV_MX] = 1.0 / p[P_MASS_X]
    prep[Q_INV_MY] = 1.0 / p[P_MASS_Y]
    prep[Q_INV_MZ] = 1.0 / p[P_MASS_Z]
    prep[Q_INV_IX] = 1.0 / p[P_INERTIA_X]
    prep[Q_INV_IY] = 1.0 / p[P_INERTIA_Y]
    prep[Q_INV_IZ] = 1.0 / p[P_INERTIA_Z]
    return prep


@njit(inline="always", **_KERNEL)
def _fin_force(prep, first, u_local, p):
    """(f_xp, f_yp) of the fin whose prepared factors start at ``prep[first]``."""
    j = u_local * prep[first + 2]  # Eq. 4.21
    return (prep[first] * _polyval(p, P_KX0, p[P_KX_N], j),
            prep[first + 1] * _polyval(p, P_KY0, p[P_KY_N], j))


@njit(inline="always", **_KERNEL)
def _surge_through_water(state, p):
    """u_r = u − (Rᵀ V_c)_x: the surge speed relative to the water (with a current)."""
    cth = math.cos(state[ITHETA])
    uc = (cth * math.cos(state[IPSI]) * p[P_CURRENT0] + cth * math.sin(state[IPSI])
          * p[P_CURRENT0 + 1] - math.sin(state[ITHETA]) * p[P_CURRENT0 + 2])
    return state[IU] - uc


# The ocean current is a compile-time choice, not a test in every derivative.  The kernels
# below take ``current`` as an argument, and their callers pass the literal True or False once
# per run (:func:`integrate`) or once per step (:func:`rk4_step_prepared`): numba inlines the
# kernel there and the constant removes the other path, so without a current the step runs
# the arithmetic of the model without one.  Testing ``p[P_CURRENT_ON]`` in each of RK4's four
# evaluations (as the current came in) cost 0.20 -> 0.31 µs a step with no current: 4.0k
# instructions a step against 2.7k (callgrind), the two paths merged into one; keeping fewer of
# the current's values live across the derivative did not help.
@njit(inline="always", **_KERNEL)
def _fin_forces(state, prep, p, out, current):
    lever_r = p[P_THRUST_ARM] * state[IR]  # the right fin's root moves at u + l r (Eq. 4.21)
    u_r = _surge_through_water(state, p) if current else state[IU]
    out[0], out[1] = _fin_force(prep, Q_FX_R, u_r + lever_r, p)
    out[2], out[3] = _fin_force(prep, Q_FX_L, u_r - lever_r, p)
    return out


@njit(**_KERNEL)
def fin_forces_prepared(state, prep, p, out):
    """(f_xp,r, f_yp,r, f_xp,l, f_yp,l) in N into ``out[0:4]`` (Eqs. 4.21-4.25) from a
    :func:`prepare_command` vector."""
    if p[P_CURRENT_ON] == 0.0:
        return _fin_forces(state, prep, p, out, False)
    return _fin_forces(state, prep, p, out, True)


@njit(**_KERNEL)
def fin_forces_into(state, command, p, out):
    """(f_xp,r, f_yp,r, f_xp,l, f_yp,l) in N into ``out[0:4]`` (Eqs. 4.21-4.25)."""
    return fin_forces_prepared(state, prepare_command(command, p, np.empty(N_PREPARED)), p, out)


# inline="always" (numba IR inlining into rk4_step_prepared's four calls) measured
# 332 -> 237 ns per RK4 step, interleaved A/B in one process; LLVM alone does not inline it.
@njit(inline="always", **_KERNEL)
def _derivative(state, prep, p, out, current):
    """:func:`derivative_prepared` with the current's path chosen by the caller: ``current``
    False ignores the current's slots of ``p`` (pass ``p[P_CURRENT_ON] != 0.0``)."""
    phi = state[IPHI]
    theta = state[ITHETA]
    psi = state[IPSI]
    u = state[IU]
    v = state[IV]
    w = state[IW]
    pr = state[IP]
    q = state[IQ]
    r = state[IR]

    cphi = math.cos(phi)
    sphi = math.sin(phi)
    cth = math.cos(theta)
    sth = math.sin(theta)
    cpsi = math.cos(psi)
    spsi = math.sin(psi)
    sec = 1.0 / cth
    tth = sth * sec

    # The water's velocity in the body frame, ν_c = Rᵀ V_c: the hydrodynamic terms (fin
    # charts, drag, lift, tail) see the relative velocity ν_r = ν − ν_c, the kinematics the
    # absolute ν.  Without a current ν_r is ν itself (not ν − 0, which could flip a zero's sign).
    if current:
        r00 = cth * cpsi
        r01 = sphi * sth * cpsi - cphi * spsi
        r02 = cphi * sth * cpsi + sphi * spsi
        r10 = cth * spsi
        r11 = sphi * sth * spsi + cphi * cpsi
        r12 = cphi * sth * spsi - sphi * cpsi
        r20 = -sth
        r21 = sphi * cth
        r22 = cphi * cth
        vx = p[P_CURRENT0]
        vy = p[P_CURRENT0 + 1]
        vz = p[P_CURRENT0 + 2]
        uc = r00 * vx + r10 * vy + r20 * vz
        vc = r01 * vx + r11 * vy + r21 * vz
        wc = r02 * vx + r12 * vy + r22 * vz
        ur = u - uc
        vr = v - vc
        wr = w - wc
    else:
        r00 = r01 = r02 = r10 = r11 = r12 = r20 = r21 = r22 = 0.0
        uc = vc = wc = 0.0
        ur = u
        vr = v
        wr = w

    # fin forces (Eqs. 4.21-4.25), at the fins' advance through the water
    lever_r = p[P_THRUST_ARM] * r
    fxr, fyr = _fin_force(prep, Q_FX_R, ur + lever_r, p)
    fxl, fyl = _fin_force(prep, Q_FX_L, ur - lever_r, p)

    # caudal fin lift, Eq. 4.19 (degrees as printed); u² atan(w/u) → 0 as u → 0
    if ur != 0.0:
        tail = -p[P_TAIL_LIFT] * ur * ur * (prep[Q_CAUDAL] + math.atan(wr / ur)) * RAD2DEG
    else:
        tail = 0.0
    # vertical force of each fin (Eq. 4.15): the lateral force turned by the centre angle
    fz_r = abs(fyr) * prep[Q_SIN_CEN_R]
    fz_l = abs(fyl) * prep[Q_SIN_CEN_L]
    bg_mg = prep[Q_BG_MG]

    fx = (fxr + fxl - p[P_CX] * ur * abs(ur)
          - math.copysign(1.0, ur) * abs(tail) * prep[Q_ABS_TAN_CAUDAL])  # Eq. 4.13
    fy = (fyr * prep[Q_COS_CEN_R] + fyl * prep[Q_COS_CEN_L]
          - p[P_CY] * vr * abs(vr) - p[P_CYUV] * abs(ur) * vr)  # Eq. 4.14
    fz = fz_r + fz_l + tail - p[P_CZ] * wr * abs(wr) - p[P_CZUW] * abs(ur) * wr  # Eq. 4.15

    tx = (p[P_ROLL_ARM] * (fz_l - fz_r)  # Eq. 4.16, sign derived from the fins' positions
          - p[P_CROLL] * pr * abs(pr) - bg_mg * sphi)
    ty = (tail * p[P_TAIL_ARM] + p[P_CZUW] * ur * wr * p[P_ZUW_ARM]  # Eq. 4.17
          - p[P_CPITCH] * q * abs(q) - bg_mg * sth)
    tz = (p[P_THRUST_ARM] * (fxr - fxl) - p[P_CYAW] * r * abs(r)  # Eq. 4.18 with C_ψ
          + p[P_YAW_LIFT_ARM] * p[P_CYUV] * ur * vr)

    mx = p[P_MASS_X]
    my = p[P_MASS_Y]
    mz = p[P_MASS_Z]
    ix = p[P_INERTIA_X]
    iy = p[P_INERTIA_Y]
    iz = p[P_INERTIA_Z]

    out[IX] = (u * cth * cpsi + v * (sphi * sth * cpsi - cphi * spsi)
               + w * (cphi * sth * cpsi + sphi * spsi))  # Eq. 4.1
    out[IY] = (u * cth * spsi + v * (sphi * sth * spsi + cphi * cpsi)
               + w * (cphi * sth * spsi - sphi * cpsi))  # Eq. 4.2
    out[IZ] = -u * sth + v * sphi * cth + w * cphi * cth  # Eq. 4.3
    out[IPHI] = pr + q * sphi * tth + r * cphi * tth  # Eq. 4.4
    out[ITHETA] = q * cphi - r * sphi  # Eq. 4.5
    out[IPSI] = (q * sphi + r * cphi) * sec  # Eq. 4.6
    # Eqs. 4.7-4.9 in the relative velocity: M ν̇_r + ω × (M ν_r) = F(ν_r).  For a uniform
    # (irrotational) current that holds for the rigid body and the added mass alike (Fossen
    # 2011, Property 10.1; a neutrally buoyant body's Froude-Krylov force cancels the rigid
    # body's share of the water's acceleration), and ν̇ = ν̇_r + ν̇_c with
    # ν̇_c = −ω × ν_c + Rᵀ dV_c/dt.
    out[IU] = (fx - mz * q * wr + my * r * vr) * prep[Q_INV_MX]  # Eq. 4.7
    out[IV] = (fy - mx * r * ur + mz * pr * wr) * prep[Q_INV_MY]  # Eq. 4.8
    out[IW] = (fz - my * pr * vr + mx * q * ur) * prep[Q_INV_MZ]  # Eq. 4.9
    if current:
        ax = p[P_CURRENT_RATE0]
        ay = p[P_CURRENT_RATE0 + 1]
        az = p[P_CURRENT_RATE0 + 2]
        out[IU] += -(q * wc - r * vc) + (r00 * ax + r10 * ay + r20 * az)
        out[IV] += -(r * uc - pr * wc) + (r01 * ax + r11 * ay + r21 * az)
        out[IW] += -(pr * vc - q * uc) + (r02 * ax + r12 * ay + r22 * az)
    out[IP] = (tx - (iz - iy) * q * r) * prep[Q_INV_IX]  # Eq. 4.10
    out[IQ] = (ty - (ix - iz) * r * pr) * prep[Q_INV_IY]  # Eq. 4.11
    out[IR] = (tz - (iy - ix) * pr * q) * prep[Q_INV_IZ]  # Eq. 4.12
    return out


@njit(inline="always", **_KERNEL)
def derivative_prepared(state, prep, p, out):
    """dstate/dt into ``out`` (Eqs. 4.1-4.19) from a :func:`prepare_command` vector; reads
    ``state``, ``prep``, ``p`` only."""
    if p[P_CURRENT_ON] == 0.0:
        return _derivative(state, prep, p, out, False)
    return _derivative(state, prep, p, out, True)


@njit(**_KERNEL)
def derivative_into(state, command, p, out):
    """dstate/dt into ``out`` (Eqs. 4.1-4.19); reads ``state``, ``command``, ``p`` only."""
    return derivative_prepared(state, prepare_command(command, p, np.empty(N_PREPARED)), p, out)


@njit(**_KERNEL)
def derivative(state, command, p):
    """dstate/dt of the 6-DOF model (pure: a new array, inputs untouched)."""
    return derivative_into(state, command, p, np.empty(N_STATE))


@njit(inline="always", **_KERNEL)
def _rk4_step(state, prep, p, dt, out, scratch, current):
    k1 = scratch[0]
    k2 = scratch[1]
    k3 = scratch[2]
    k4 = scratch[3]
    tmp = scratch[4]
    half = 0.5 * dt
    _derivative(state, prep, p, k1, current)
    for i in range(N_STATE):
        tmp[i] = state[i] + half * k1[i]
    _derivative(tmp, prep, p, k2, current)
    for i in range(N_STATE):
        tmp[i] = state[i] + half * k2[i]
    _derivative(tmp, prep, p, k3, current)
    for i in range(N_STATE):
        tmp[i] = state[i] + dt * k3[i]
    _derivative(tmp, prep, p, k4, current)
    sixth = dt / 6.0
    for i in range(N_STATE):
        out[i] = state[i] + sixth * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    return out


# The RK4 step for loops that choose the current's path once per run (``sim.runs.sweep``'s run and
# replay kernels, like :func:`integrate`): ``current`` must be a literal True/False at the call,
# so numba inlines the step and drops the other path from the loop's body.
rk4_step_with = _rk4_step


@njit(**_KERNEL)
def _rk4_step_still(state, prep, p, dt, out, scratch):
    return _rk4_step(state, prep, p, dt, out, scratch, False)


@njit(**_KERNEL)
def _rk4_step_current(state, prep, p, dt, out, scratch):
    return _rk4_step(state, prep, p, dt, out, scratch, True)


@njit(**_KERNEL)
def rk4_step_prepared(state, prep, p, dt, out, scratch):
    """One classical RK4 step from ``state`` into ``out`` (may be ``state`` itself) holding
    the command prepared in ``prep``.  ``scratch`` is a (5, 12) work array: no allocation.

    The current's flag is read once here, not in each of the four evaluations.  A loop that
    calls this every step (``sim.runs.sweep``'s kernels) still holds both compiled paths in its
    body and pays for it: ``sweep.run_summary`` takes 0.32 µs a step against 4d224a2's 0.20
    (a bare loop of this call 0.25 µs; 0.30 with the two paths inlined side by side, whose
    common code LLVM merged, so they are two kernels).  :func:`integrate` chooses once per run:
    0.17 µs."""
    if p[P_CURRENT_ON] == 0.0:
        return _rk4_step_still(state, prep, p, dt, out, scratch)
    return _rk4_step_current(state, prep, p, dt, out, scratch)


@njit(**_KERNEL)
def rk4_step(state, command, p, dt, out, scratch):
    """One classical RK4 step (the thesis's integrator, §4.3.1) from ``state`` into ``out``
    (may be ``state`` itself) holding ``command``.  ``scratch`` is a (5, 12) work array."""
    prep = np.empty(N_PREPARED)
    prepare_command(command, p, prep)
    return rk4_step_prepared(state, prep, p, dt, out, scratch)


# Stop conditions for :func:`integrate` (checked after every step).
STOP_NONE = 0
STOP_U_BELOW = 1  # stop once u <= value (a translational brake: "until u ≤ 0")
STOP_U_ABOVE = 2
STOP_R_BELOW = 3  # stop once r <= value (rotational brake of a left turn)
STOP_R_ABOVE = 4  # stop once r >= value (rotational brake of a right turn)


@njit(inline="always", **_KERNEL)
def _integrate(state, prep, p, dt, n_steps, stop_kind, stop_value, log_states, log_forces,
               log_first, log_every, previous, current):
    scratch = np.empty((5, N_STATE))
    forces = np.empty(4)
    row = log_first
    for k in range(n_steps):
        for i in range(N_STATE):
            previous[i] = state[i]
        _rk4_step(state, prep, p, dt, state, scratch, current)
        if log_every > 0 and (k + 1) % log_every == 0 and row < log_states.shape[0]:
            for i in range(N_STATE):
                log_states[row, i] = state[i]
            _fin_forces(state, prep, p, forces, current)
            for i in range(4):
                log_forces[row, i] = forces[i]
            row += 1
        if stop_kind == STOP_U_BELOW and state[IU] <= stop_value:
            return k + 1
        if stop_kind == STOP_U_ABOVE and state[IU] >= stop_value:
            return k + 1
        if stop_kind == STOP_R_BELOW and state[IR] <= stop_value:
            return k + 1
        if stop_kind == STOP_R_ABOVE and state[IR] >= stop_value:
            return k + 1
    return n_steps


@njit(**_KERNEL)
def integrate(state, command, p, dt, n_steps, stop_kind, stop_value, log_states, log_forces,
              log_first, log_every, previous):
    """Advance ``state`` in place by up to ``n_steps`` RK4 steps at constant ``command``.

    Every ``log_every``-th state (and the fin forces there) is written to ``log_states`` /
    ``log_forces`` from row ``log_first`` on (pass 0-row arrays to log nothing).  Stops early
    when the stop condition holds; ``previous`` then holds the state before the last step, so
    a caller can locate the crossing inside that step (:func:`locate_stop`).  Returns the
    number of steps taken.  The current (or its absence) holds over the run: the flag is read
    once, and the loop compiled for it runs."""
    prep = prepare_command(command, p, np.empty(N_PREPARED))  # the command holds: once
    if p[P_CURRENT_ON] == 0.0:
        return _integrate(state, prep, p, dt, n_steps, stop_kind, stop_value, log_states,
                          log_forces, log_first, log_every, previous, False)
    return _integrate(state, prep, p, dt, n_steps, stop_kind, stop_value, log_states,
                      log_forces, log_first, log_every, previous, True)


def stop_margin(state, stop_kind, stop_value) -> float:
    """How far ``state`` is from its stop condition (≤ 0 once it holds)."""
    if stop_kind in (STOP_U_BELOW, STOP_R_BELOW):
        return float(state[IU if stop_kind == STOP_U_BELOW else IR] - stop_value)
    if stop_kind in (STOP_U_ABOVE, STOP_R_ABOVE):
        return float(stop_value - state[IU if stop_kind == STOP_U_ABOVE else IR])
    return 1.0


def locate_stop(previous, command, p, dt, stop_kind, stop_value, out=None):
    """The partial step h ∈ (0, dt] at which the RK4 map from ``previous`` meets the stop
    condition, found by root finding on the map itself (so the stopping time does not carry
    the step size as an error); returns ``(h, state_at_h)``."""
    from scipy.optimize import brentq

    scratch = np.empty((5, N_STATE))
    trial = np.empty(N_STATE)

    def margin(h):
        rk4_step(previous, command, p, h, trial, scratch)
        return stop_margin(trial, stop_kind, stop_value)

    if stop_margin(previous, stop_kind, stop_value) <= 0.0:
        h = 0.0
    elif margin(dt) > 0.0:
        h = dt
    else:
        h = brentq(margin, 0.0, dt, xtol=1e-14, rtol=1e-14)
    result = np.empty(N_STATE) if out is None else out
    if h > 0.0:
        rk4_step(previous, command, p, h, result, scratch)
    else:
        result[:] = previous
    return h, result


# --- plain-numpy reference (tested equal to the kernels) ----------------------------------
def _fin_forces_reference(state, command, p, u_through_water=None):
    fl = p[P_FL]
    u_r = state[IU] if u_through_water is None else u_through_water
    out = []
    for n, amp, u_local, sign in (
        (command[C_NR], command[C_AMP_R], u_r + p[P_THRUST_ARM] * state[IR], 1.0),
        (command[C_NL], command[C_AMP_L], u_r - p[P_THRUST_ARM] * state[IR], -1.0),
    ):
        if n == 0.0:
            out += [0.0, 0.0]
            continue
        j = u_local / (n * fl)
        kx_poly = np.polyval(p[P_KX0:P_KX0 + int(p[P_KX_N])], j)
        ky_poly = np.polyval(p[P_KY0:P_KY0 + int(p[P_KY_N])], j)
        amp_scale = np.power(amp / p[P_THETA_REF], p[P_THETA_EXP])
        out.append(p[P_RHO] * p[P_KX_SCALE] * kx_poly * amp_scale * n * np.abs(n) * fl ** 4)
        out.append(sign * p[P_RHO] * p[P_KY_SCALE] * ky_poly * amp_scale * n ** 2 * fl ** 4)
    return np.array(out, dtype=float)


def derivative_reference(state, command, p):
    """The same model written with numpy, matrix form, for testing the compiled kernel."""
    state = np.asarray(state, dtype=float)
    command = np.asarray(command, dtype=float)
    phi, theta, psi = state[3:6]
    nu = state[6:9]
    omega = state[9:12]
    # Eqs. 4.1-4.6: position rate = R(φ, θ, ψ) ν, Euler rates = T(φ, θ) ω
    cph, sph, cth, sth, cps, sps = (np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta),
                                    np.cos(psi), np.sin(psi))
    rotation = np.array([
        [cth * cps, sph * sth * cps - cph * sps, cph * sth * cps + sph * sps],
        [cth * sps, sph * sth * sps + cph * cps, cph * sth * sps - sph * cps],
        [-sth, sph * cth, cph * cth],
    ])
    euler_rates = np.array([
        [1.0, sph * sth / cth, cph * sth / cth],
        [0.0, cph, -sph],
        [0.0, sph / cth, cph / cth],
    ])
    # the hydrodynamic terms see the velocity through the water, ν_r = ν − Rᵀ V_c
    nu_c = rotation.T @ p[P_CURRENT0:P_CURRENT0 + 3]
    nu_r = nu - nu_c
    u, v, w = nu_r
    fxr, fyr, fxl, fyl = _fin_forces_reference(state, command, p, u_through_water=u)
    cen = np.array([command[C_CEN_R], command[C_CEN_L]])
    ang = command[C_CAUDAL]
    tail = 0.0 if u == 0 else -p[P_TAIL_LIFT] * u**2 * np.degrees(ang + np.arctan(w / u))
    fz_fins = np.abs([fyr, fyl]) * np.sin(-cen)
    drag = np.array([p[P_CX], p[P_CY], p[P_CZ]]) * nu_r * np.abs(nu_r)
    force = np.array([
        fxr + fxl - np.sign(u) * abs(tail) * abs(np.tan(ang)),
        np.dot([fyr, fyl], np.cos(cen)) - p[P_CYUV] * abs(u) * v,
        fz_fins.sum() + tail - p[P_CZUW] * abs(u) * w,
    ]) - drag
    # fins sit at y = ∓bB/2 (right, left): (r × F)_x = y F_z − z F_y with z = 0
    positions_y = np.array([-p[P_ROLL_ARM], p[P_ROLL_ARM]])
    restoring = command[C_BG] * p[P_MASS] * p[P_G] * np.sin([phi, theta])
    moment = np.array([
        np.dot(positions_y, fz_fins) - restoring[0],
        tail * p[P_TAIL_ARM] + p[P_CZUW] * u * w * p[P_ZUW_ARM] - restoring[1],
        p[P_THRUST_ARM] * (fxr - fxl) + p[P_YAW_LIFT_ARM] * p[P_CYUV] * u * v,
    ]) - np.array([p[P_CROLL], p[P_CPITCH], p[P_CYAW]]) * omega * np.abs(omega)
    mass = np.array([p[P_MASS_X], p[P_MASS_Y], p[P_MASS_Z]])
    inertia = np.array([p[P_INERTIA_X], p[P_INERTIA_Y], p[P_INERTIA_Z]])
    # Eqs. 4.7-4.12 in the relative velocity: M ν̇_r + ω × (M ν_r) = F(ν_r), I ω̇ + ω × (I ω) = T;
    # the water's own acceleration seen in the body frame is ν̇_c = −ω × ν_c + Rᵀ dV_c/dt
    nu_c_dot = -np.cross(omega, nu_c) + rotation.T @ p[P_CURRENT_RATE0:P_CURRENT_RATE0 + 3]
    nu_dot = (force - np.cross(omega, mass * nu_r)) / mass + nu_c_dot
    omega_dot = (moment - np.cross(omega, inertia * omega)) / inertia
    return np.concatenate([rotation @ nu, euler_rates @ omega, nu_dot, omega_dot])


# --- stepping API -------------------------------------------------------------------------
@dataclass(frozen=True)
class FinForces:
    """The quasi-steady fin forces (N, body frame) at the simulator's current state."""

    right_x_n: float
    right_y_n: float
    left_x_n: float
    left_y_n: float


class Simulator:
    """Model-4 in the 6-DOF model, stepped by fixed-step RK4.

    >>> sim = Simulator()                     # model4 preset, chart ch4, dt = 0.01 s
    >>> state = sim.step(FinCommand.both(1.0))
    >>> sim.time, bool(sim.state[IU] > 0)
    (0.01, True)

    Stable API (the board emulator and teleop build on it):

    * ``Simulator(params=None, chart="ch4", dt=0.01, current=None)`` — params: a
      VehicleParams (default the ``model4`` preset); chart: a preset name, a chart file path
      or a FinChart; current: a :class:`sim.model.current.OceanCurrent` or an earth-frame
      (x, y, z) m/s vector (default none).  A varying current is evaluated at the start of
      every step and held over it.
    * ``reset(state=None)`` — back to rest at the origin, or to a given 12-vector; time 0.
    * ``step(command: FinCommand) -> state`` — one RK4 step of ``dt`` seconds holding the
      command; returns a copy of the new state.
    * ``state`` (copy, 12 floats, :data:`STATE_NAMES` order), ``time`` (s), ``dt`` (s),
      ``fin_forces`` (:class:`FinForces` at the current state and last command),
      ``params``, ``chart``, ``param_vector``.
    """

    def __init__(self, params: VehicleParams | None = None, chart: FinChart | str = "ch4",
                 dt: float = 0.01, current=None):
        if not (isinstance(dt, int | float) and math.isfinite(dt) and dt > 0):
            raise InputError(f"time step dt must be a finite number > 0 s, got {dt!r}")
        self.params = load_preset() if params is None else params
        self.chart = load_chart(chart) if isinstance(chart, str) else chart
        self.dt = float(dt)
        self.param_vector = pack_params(self.params, self.chart)
        self.current = current if isinstance(current, OceanCurrent) else parse_current(current)
        self._apply_current(0.0)
        self._state = np.zeros(N_STATE)
        self._scratch = np.empty((5, N_STATE))
        self._forces = np.zeros(4)
        self._command_vec = pack_command(FinCommand(), self.params)
        self._prepared = prepare_command(self._command_vec, self.param_vector,
                                         np.empty(N_PREPARED))
        self._last_command: FinCommand | None = None
        self._steps = 0

    def reset(self, state=None, keep_time: bool = False) -> np.ndarray:
        """Rest at the origin (or ``state``); time back to 0 (unless ``keep_time``: a stepping
        loop that moved the state to a located stop goes on with its clock); returns the
        state."""

        if state is None:
            self._state[:] = 0.0
        else:
            arr = np.asarray(state, dtype=float)
            if arr.shape != (N_STATE,) or not np.all(np.isfinite(arr)):
                raise InputError(f"a state is {N_STATE} finite numbers ({', '.join(STATE_NAMES)})")
            self._state[:] = arr
        if not keep_time:
            self._steps = 0
        self._forces[:] = 0.0
        self._last_command = None
        return self.state

    def set_params(self, params: VehicleParams) -> None:
        """Take a new parameter set at once (keeping the state, the time and the current):
        ``param_vector[:] = pack_params(...)`` alone would drop the current's slots."""
        self.params = params
        self.param_vector[:] = pack_params(params, self.chart)
        self._apply_current(self.time)
        self._last_command = None  # re-prepare the command with the new coefficients

    def _apply_current(self, time_s: float) -> None:
        velocity, rate = self.current.at(time_s)
        set_current(self.param_vector, velocity, rate)

    def step(self, command: FinCommand) -> np.ndarray:
        """Advance one step of ``dt`` holding ``command``; returns the new state (a copy)."""
        if not self.current.steady:
            self._apply_current(self.time)
        if command is not self._last_command:
            pack_command(command, self.params, out=self._command_vec)
            prepare_command(self._command_vec, self.param_vector, self._prepared)
            self._last_command = command
        rk4_step_prepared(self._state, self._prepared, self.param_vector, self.dt, self._state,
                          self._scratch)
        fin_forces_prepared(self._state, self._prepared, self.param_vector, self._forces)
        self._steps += 1
        return self._state.copy()

    @property
    def state(self) -> np.ndarray:
        return self._state.copy()

    @property
    def time(self) -> float:
        # counted in steps so that a long run does not accumulate round-off in the clock
        return self._steps * self.dt

    @property
    def fin_forces(self) -> FinForces:
        f = self._forces
        return FinForces(float(f[0]), float(f[1]), float(f[2]), float(f[3]))


def load_kernels(params: VehicleParams | None = None, chart: FinChart | str = "ch4") -> None:
    """Compile (or load from numba's cache) the kernels a real-time client runs -- the
    estimator's step (``prepare_command``, ``rk4_step_prepared``) and the autopilot's design
    linearisation (``derivative``) -- on the caller's thread, with the types they run with.

    numba's compiler holds the GIL for up to ~0.6 s at a stretch (8 s for these on a fresh
    install, 2 s more on the first stabilised mode): compiled lazily, on a board client's
    first command, it starved the client's heartbeat thread past the board's 0.3 s watchdog
    (the emulator's failsafe then ended a lockstep brake's run-up early).  A board client
    calls this before its threads start; from a warm cache it costs the cache's load only."""
    p = pack_params(params, chart)
    command = pack_command(FinCommand(), params)
    prep = np.empty(N_PREPARED)
    prepare_command(command, p, prep)
    state = np.zeros(N_STATE)
    rk4_step_prepared(state, prep, p, 0.01, np.empty(N_STATE), np.empty((5, N_STATE)))
    derivative(state, command, p)
