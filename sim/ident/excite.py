"""Excitation plans for system identification: a scenario that moves every coefficient.

``squidctl sim excite`` writes a scenario file (``sim.runs.scenario`` format) of stepped segments,
each one of a kind that drives one part of the model (Chapter 4):

* ``surge``  — both fins at one frequency: thrust against Cx·u|u| and the Kx chart scale
  (Eqs. 4.13, 4.22-4.23);
* ``brake``  — both waves reversed (§3.3.1): the thrust chart at negative advance ratio;
* ``coast``  — flat fins: the free decay of every velocity, pure drag and damping
  (Cx … Cψ, Eq. 4.26);
* ``turn``   — differential frequencies (turning in place included): Cψ, the thrust lever,
  sway with C_yuv·|u|v and Cy·v|v| (Eqs. 4.14, 4.18);
* ``heave``  — both centres θc up or down: vertical fin force against Cz·w|w| and C_zuw·|u|w
  (Eq. 4.15) and the pitch moment C_zuw·u·w·bL/4 (Eq. 4.17);
* ``roll``   — opposite centres on the two fins: the roll moment of the vertical fin forces
  against Cφ·p|p| and BG (Eq. 4.16);
* ``pitch``  — the caudal fin: tail lift (Eq. 4.19) against Cθ·q|q| and BG (Eq. 4.17);
* ``mixed``  — everything drawn at once.

The kinds come in a seeded random order, each cycle drawing every kind once (heave twice),
with seeded random settings and durations; a kind none of whose candidates keeps the tracks
inside the box is replaced by a coast or a brake, so a plan in a tight box can miss a kind
altogether (the 300 s seed-1 plan in 8×4×4 m has no pitch segment).  Every command is checked against the vehicle's limits (servo range
θmax + |θc|, caudal range, servo rate 2π|N|θmax).  To stay in the tank, each segment is chosen
from a few seeded candidates by simulating them on the base model (one batched call of
``sim.runs.sweep.replay_kernel``) from the state the plan has reached, followed by 10 s of flat
fins: a candidate must keep the whole track a margin inside ``box`` (centred on the start
point); of those, the one whose track stays furthest from the walls is taken.  Each candidate is simulated on three
models at once — the base, a fast variant (every drag and lift coefficient ×0.8, the Kx and
Ky chart scales ×1.2) and a slow one (×1.2, ×0.8) — and must keep all three inside: the plan is for a vehicle whose coefficients are not known
yet.  Heave comes
twice per cycle and lasts longer: with the heave added mass (Table 4.1) it is the slowest
motion, and the one that parts Cz from C_zuw (heaving while turning in place, u ≈ 0).  A real vehicle differs from the base
model, so the margin (default 0.5 m) is there for that.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.core.commands import FinCommand, FinWave
from sim.core.errors import InputError
from sim.ident.flightlog import FlightLog
from sim.model import sixdof
from sim.model.envelope import envelope_for
from sim.model.params import VehicleParams
from sim.runs.scenario import Scenario, Segment
from sim.runs.sweep import replay_kernel

KINDS = ("surge", "brake", "coast", "turn", "heave", "roll", "pitch", "mixed", "heave")
_DURATIONS = {"surge": (6, 12), "brake": (2, 4), "coast": (4, 8), "turn": (5, 10),
              "heave": (8, 16), "roll": (4, 8), "pitch": (6, 12), "mixed": (5, 10)}
SAMPLE_S = 0.1  # segment durations are whole multiples of this (a 10 Hz log sees each change)


@dataclass(frozen=True)
class PlannedSegment:
    kind: str
    command: FinCommand
    duration_s: float


@dataclass
class ExcitationPlan:
    segments: list[PlannedSegment]
    box_m: tuple[float, float, float]
    seed: int
    min_margin_m: float  # smallest distance of any variant's track from a wall
    track: np.ndarray  # (n, 12) the base model's states at SAMPLE_S

    @property
    def duration_s(self) -> float:
        return sum(s.duration_s for s in self.segments)

    def to_toml(self, dt: float = 0.01, log_every: int = 10, params_file: str | None = None,
                name: str = "excite") -> str:
        lines = [f'name = "{name}"',
                 f'description = "identification excitation, seed {self.seed}, box '
                 f'{self.box_m[0]:g}x{self.box_m[1]:g}x{self.box_m[2]:g} m, '
                 f'{self.duration_s:g} s (squidctl sim excite)"',
                 f"dt = {dt!r}", f"log_every = {log_every}"]
        if params_file:
            lines.append(f'params = "{params_file}"')
        for seg in self.segments:
            c = seg.command
            lines += ["", "[[segment]]", f"duration = {seg.duration_s:.1f}",
                      f'label = "{seg.kind}"',
                      f"right = {{ freq_hz = {c.right.freq_hz:.3f}, amplitude_deg = "
                      f"{c.right.amplitude_deg:.2f}, center_deg = {c.right.center_deg:.2f} }}",
                      f"left = {{ freq_hz = {c.left.freq_hz:.3f}, amplitude_deg = "
                      f"{c.left.amplitude_deg:.2f}, center_deg = {c.left.center_deg:.2f} }}",
                      f"caudal_deg = {c.caudal_deg:.2f}"]
        return "\n".join(lines) + "\n"


def parse_box(text: str) -> tuple[float, float, float]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3 or not all(math.isfinite(v) and v > 0 for v in values):
        raise InputError(f"--box {text!r}: write LENGTH,WIDTH,DEPTH in m, e.g. 8,4,4")
    return values  # type: ignore[return-value]


def _draw(kind: str, rng: np.random.Generator, max_freq: float, max_amp: float,
          max_center: float, max_caudal: float) -> FinCommand:
    def amp():
        return float(rng.uniform(0.6, 1.0) * max_amp)

    def freq(low=0.5):
        return float(rng.uniform(low, max_freq))

    def sign():
        return float(rng.choice([-1.0, 1.0]))

    if kind == "surge":
        a = amp()
        return FinCommand.both(freq(), a)
    if kind == "brake":
        return FinCommand.both(-freq(), amp())
    if kind == "coast":
        return FinCommand()
    if kind == "turn":
        right = sign() * freq(0.3)
        left = right
        while abs(left - right) < 0.5:  # a turn, not straight running
            left = float(rng.uniform(-max_freq, max_freq))
        return FinCommand(FinWave(right, amp()), FinWave(left, amp()))
    if kind == "heave":  # moving, or turning in place (w at u ≈ 0 parts Cz from C_zuw)
        c = sign() * float(rng.uniform(0.5, 1.0) * max_center)
        a, f = amp(), freq()
        left = f if rng.random() < 0.5 else -f
        return FinCommand(FinWave(f, a, c), FinWave(left, a, c))
    if kind == "roll":
        c = sign() * float(rng.uniform(0.5, 1.0) * max_center)
        f, a = freq(), amp()
        return FinCommand(FinWave(f, a, c), FinWave(f, a, -c))
    if kind == "pitch":
        f, a = freq(), amp()
        return FinCommand.both(f, a, caudal_deg=sign() * float(rng.uniform(0.5, 1.0)
                                                               * max_caudal))
    return FinCommand(
        FinWave(float(rng.uniform(-max_freq, max_freq)), amp(),
                float(rng.uniform(-max_center, max_center))),
        FinWave(float(rng.uniform(-max_freq, max_freq)), amp(),
                float(rng.uniform(-max_center, max_center))),
        caudal_deg=float(rng.uniform(-max_caudal, max_caudal)))


def _rounded(command: FinCommand) -> FinCommand:
    """The command as the scenario file writes it (0.001 Hz, 0.01°), so the file's run is
    the plan's track exactly.  Rounding towards zero keeps it inside the limits."""
    def wave(w: FinWave) -> FinWave:
        return FinWave(math.trunc(w.freq_hz * 1000) / 1000,
                       math.trunc(w.amplitude_deg * 100) / 100,
                       math.trunc(w.center_deg * 100) / 100)

    return FinCommand(wave(command.right), wave(command.left),
                      math.trunc(command.caudal_deg * 100) / 100, command.bg_m)


def check_command(command: FinCommand, params: VehicleParams) -> None:
    """The vehicle's command envelope (sim.model.envelope), and stricter: an excitation plan keeps
    inside the servo rate too, so the real fins follow the logged commands exactly."""

    envelope = envelope_for(params)
    problem = envelope.command_problem(command)
    if problem:
        raise InputError(problem)
    for side, wave in (("right", command.right), ("left", command.left)):
        peak = envelope.peak_ray_speed_deg_s(wave.freq_hz, wave.amplitude_deg)
        if peak > params.servo_rate_deg_s * (1 + 1e-9):
            raise InputError(f"{side} fin: peak ray speed {peak:.0f}°/s exceeds the servo rate "
                             f"{params.servo_rate_deg_s:g}°/s")


def _margin(track: np.ndarray, box: tuple[float, float, float]) -> float:
    """Smallest distance of the track (earth X, Y, Z) from the box's walls: the box is
    centred on the start (0, 0, 0)."""
    half = np.array(box) / 2
    return float(np.min(half - np.abs(track[:, :3])))


def _model_variants(params: VehicleParams, chart, model_factors) -> list[np.ndarray]:
    """Packed parameter rows of the base model, a fast one (every drag and lift coefficient
    ×0.8, the Kx and Ky chart scales ×1.2) and a slow one (×1.2 and ×0.8): the plan must keep
    all of them inside the box, since the vehicle is not the base model."""
    hydro = ("drag_x_kg_m", "drag_y_kg_m", "drag_z_kg_m", "roll_damping_kg_m2",
             "pitch_damping_kg_m2", "yaw_damping_kg_m2", "lift_yuv_kg_m", "lift_zuw_kg_m",
             "tail_lift_kg_m_deg")
    rows = [sixdof.pack_params(params, chart)]
    for factor in model_factors:
        variant = sixdof.pack_params(params.replace(
            source="excite: robustness variant",
            **{k: getattr(params, k) * factor for k in hydro}), chart)
        variant[sixdof.P_KX_SCALE] *= 2 - factor  # less drag, more thrust: the fast one
        variant[sixdof.P_KY_SCALE] *= 2 - factor
        rows.append(variant)
    return rows


def _candidates(kind, rng, count, durations, left_s, params, limits):
    """``count`` drawn commands of ``kind`` with their durations, then flat fins and a brake
    (both waves reversed), always candidates too: when no command of this kind keeps every
    model clear, whichever does best is taken.  The draws are in the order the plan's seed
    has always made them."""
    low, high = durations
    max_freq, max_amp, max_center_deg, max_caudal = limits
    options = []
    for _ in range(count):
        command = _rounded(_draw(kind, rng, max_freq, max_amp, max_center_deg, max_caudal))
        check_command(command, params)
        duration = round(float(rng.uniform(low, high)) / SAMPLE_S) * SAMPLE_S
        options.append((command, max(SAMPLE_S, min(duration, left_s))))
    coast = round(float(rng.uniform(4, 8)) / SAMPLE_S) * SAMPLE_S
    brake = round(float(rng.uniform(2, 4)) / SAMPLE_S) * SAMPLE_S
    options.append((FinCommand(), max(SAMPLE_S, min(coast, left_s))))
    options.append((_rounded(_draw("brake", rng, max_freq, max_amp, max_center_deg,
                                   max_caudal)), max(SAMPLE_S, min(brake, left_s))))
    return options


def plan_excitation(params: VehicleParams, chart, duration_s: float = 300.0, seed: int = 1,
                    box_m: tuple[float, float, float] = (8.0, 4.0, 4.0),
                    margin_m: float = 0.5, candidates: int = 12,
                    max_freq_hz: float = 1.5, max_amplitude_deg: float = 45.0,
                    max_center_deg: float = 30.0, max_caudal_deg: float = 30.0,
                    coast_check_s: float = 10.0,
                    model_factors: tuple[float, ...] = (0.8, 1.2)) -> ExcitationPlan:
    """A seeded stepped plan of ``duration_s`` seconds inside ``box_m`` (see the docstring)."""

    if not (math.isfinite(duration_s) and 10.0 <= duration_s <= 24 * 3600):
        raise InputError(f"--duration must be 10 s .. 24 h, got {duration_s!r}")
    if min(box_m) <= 2 * margin_m:
        raise InputError(f"--box {box_m}: every side must be longer than twice the margin "
                         f"({2 * margin_m:g} m)")
    # the envelope's limits (sim.model.envelope), so each drawn command is legal; the servo rate
    # caps the frequency at the largest amplitude

    envelope = envelope_for(params)
    max_amp = min(max_amplitude_deg, envelope.servo_range_deg - max_center_deg)
    max_freq = min(max_freq_hz, envelope.max_freq_hz,
                   envelope.servo_rate_deg_s / envelope.peak_ray_speed_deg_s(1.0, max_amp))
    max_caudal = min(max_caudal_deg, envelope.caudal_range_deg)
    rng = np.random.default_rng(seed)
    variants = _model_variants(params, chart, model_factors)
    p_rows = np.array(variants)
    n_var = len(variants)
    dt, substeps = 0.01, int(round(SAMPLE_S / 0.01))
    states = np.zeros((n_var, sixdof.N_STATE))
    track = [states[0].copy()]
    segments: list[PlannedSegment] = []
    order: list[str] = []
    clock = 0.0
    coast_rows = int(round(coast_check_s / SAMPLE_S))
    worst = math.inf
    flat = sixdof.pack_command(FinCommand(), params)

    def simulate(options):
        """Each option, then flat fins, from every variant's state: (margins, outputs)."""
        rows = [int(round(d / SAMPLE_S)) + 1 for _, d in options]
        length = max(rows) + coast_rows
        log = np.tile(flat, (len(options) * length, 1))
        for i, ((command, _), n) in enumerate(zip(options, rows, strict=True)):
            log[i * length + 1:i * length + n] = sixdof.pack_command(command, params)
        starts = np.arange(len(options)) * length
        out = np.empty((n_var, len(options) * length, sixdof.N_STATE))
        replay_kernel(np.repeat(states, len(options), axis=0), starts, starts + length, log,
                      p_rows, np.repeat(np.arange(n_var), len(options)),
                      np.tile(np.arange(len(options)), n_var), dt, substeps, out)
        margins = [min(_margin(out[v, a:a + length], box_m) for v in range(n_var))
                   for a in starts]
        return margins, out, starts, rows

    while clock < duration_s - 1e-9:
        if not order:
            order = list(rng.permutation(KINDS))
        kind = order.pop()
        low, high = _DURATIONS[kind]
        left_s = round((duration_s - clock) / SAMPLE_S) * SAMPLE_S
        options = _candidates(kind, rng, candidates, (low, high), left_s, params,
                              (max_freq, max_amp, max_center_deg, max_caudal))
        margins, out, starts, rows = simulate(options)
        clear = [i for i, m in enumerate(margins[:-2]) if m >= margin_m]
        best = (clear[int(np.argmax([margins[i] for i in clear]))] if clear
                else int(np.argmax(margins)))
        if best >= len(options) - 2:
            kind = ("coast", "brake")[best - (len(options) - 2)]
        command, duration = options[best]
        a = starts[best]
        chosen = out[:, a:a + rows[best]]
        worst = min(worst, min(_margin(chosen[v], box_m) for v in range(n_var)))
        track.extend(chosen[0, 1:])
        states = chosen[:, -1].copy()
        segments.append(PlannedSegment(kind, command, float(duration)))
        clock += duration
    return ExcitationPlan(segments, tuple(box_m), seed, worst, np.array(track))


def scenario_of(plan: ExcitationPlan, dt: float = 0.01, log_every: int = 10):
    """The plan as a :class:`sim.runs.scenario.Scenario` (the same one its TOML file gives)."""

    return Scenario("excite", tuple(Segment(s.command, s.duration_s, label=s.kind)
                                    for s in plan.segments), dt, log_every=log_every)


def plan_log(plan: ExcitationPlan, params: VehicleParams):
    """The base model's track of the plan as a :class:`sim.ident.flightlog.FlightLog` (10 Hz)."""

    commands = [sixdof.pack_command(plan.segments[0].command, params)]
    for seg in plan.segments:
        rows = int(round(seg.duration_s / SAMPLE_S))
        commands += [sixdof.pack_command(seg.command, params)] * rows
    commands = np.array(commands)
    n = min(len(commands), len(plan.track))
    return FlightLog("plan", np.arange(n) * SAMPLE_S, plan.track[:n, :6].copy(), commands[:n],
                     plan.track[:n, 6:].copy())


def kind_summary(plan: ExcitationPlan) -> dict[str, dict]:
    out: dict[str, dict] = {}
    for seg in plan.segments:
        entry = out.setdefault(seg.kind, {"segments": 0, "seconds": 0.0})
        entry["segments"] += 1
        entry["seconds"] += seg.duration_s
    return out
