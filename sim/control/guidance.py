"""Line-of-sight guidance for waypoint following (Fossen, *Handbook of Marine Craft
Hydrodynamics and Motion Control*, 2011, §10.3.2, lookahead-based steering).

For the path segment from waypoint p_k to p_{k+1} with path angle α_k = atan2(Δy, Δx), the
along-track and cross-track errors of the position (x, y) are

    s = (x − x_k) cos α_k + (y − y_k) sin α_k
    e = −(x − x_k) sin α_k + (y − y_k) cos α_k                       (Fossen Eq. 10.68)

and the desired course is χ_d = α_k + atan(−e / Δ) with the lookahead distance Δ > 0
(Eq. 10.73-10.75).  The speed is scheduled for the corners (:func:`corner_speed`): Model-4's
hull gives almost no side force from drift (C_yuv ≈ 0), so a turn at cruising speed skids
wide; it slows before a sharp turn so as to turn nearly in place, as the thesis's vehicle
does (§3.3.1).  The next segment starts when the vehicle is within the acceptance radius
of p_{k+1} or has passed it along the track (s ≥ the segment's length).  Waypoints are in
the model's earth frame (x, y, z up: a waypoint's depth is −z).
"""

from __future__ import annotations

import math

import numpy as np

from sim.core.errors import InputError

SHARP_TURN_RAD = math.radians(30.0)


class LineOfSight:
    """Lookahead LOS over a polyline that starts at the vehicle's position."""

    def __init__(self, waypoints, start_xy, lookahead_m: float, acceptance_m: float):
        if lookahead_m <= 0 or acceptance_m <= 0:
            raise InputError("LOS lookahead and acceptance radius must be > 0 m")
        points = []
        for k, point in enumerate(waypoints):
            if len(point) not in (2, 3) or not all(math.isfinite(float(c)) for c in point):
                raise InputError(f"waypoint {k + 1} must be [x, y] or [x, y, z] finite numbers")
            points.append((float(point[0]), float(point[1]),
                           float(point[2]) if len(point) == 3 else None))
        self.path = [(float(start_xy[0]), float(start_xy[1]), None)] + points
        self.lookahead = lookahead_m
        self.acceptance = acceptance_m
        self.index = 1  # heading for path[index], from path[index - 1]
        self.done = False
        self.cross_track_m = 0.0
        self.to_go_m = 0.0  # distance to the active waypoint
        self.turn_rad = 0.0  # the course change at the active waypoint (0 at the last)

    @property
    def final_xy(self) -> tuple[float, float]:
        return self.path[-1][0], self.path[-1][1]

    def segment(self):
        a, b = self.path[self.index - 1], self.path[self.index]
        return a, b

    def advance(self) -> None:
        """Start the next segment (after a stop and turn at a sharp corner)."""
        if self.index + 1 < len(self.path):
            self.index += 1
        else:
            self.done = True

    @property
    def corner_xy(self) -> tuple[float, float]:
        return self.path[self.index][0], self.path[self.index][1]

    @property
    def next_course_rad(self) -> float:
        if self.index + 1 >= len(self.path):
            (xa, ya, _), (xb, yb, _) = self.segment()
        else:
            (xa, ya, _), (xb, yb, _) = self.path[self.index], self.path[self.index + 1]
        return math.atan2(yb - ya, xb - xa)

    def update(self, x: float, y: float) -> tuple[float, float | None, bool]:
        """(χ_d [rad], depth of the active waypoint [m] or None, all waypoints reached).

        Before a turn sharper than ``SHARP_TURN_RAD`` the next segment does not start here:
        the autopilot stops at the waypoint, turns in place and calls :meth:`advance`,
        because Model-4 cannot push sideways at rest (``sim.control.allocation``) and a turn made
        while still moving carries it off the path."""
        while not self.done:
            (xa, ya, _), (xb, yb, _) = self.segment()
            length = math.hypot(xb - xa, yb - ya)
            alpha = math.atan2(yb - ya, xb - xa)
            along = (x - xa) * math.cos(alpha) + (y - ya) * math.sin(alpha)
            arrived = math.hypot(xb - x, yb - y) <= self.acceptance or along >= length
            if self._turn_after(self.index) > SHARP_TURN_RAD:
                arrived = False  # a sharp corner is left by advance(), after a stop and turn
            if arrived:
                if self.index + 1 < len(self.path):
                    self.index += 1
                    continue
                self.done = True
            break
        (xa, ya, _), (xb, yb, zb) = self.segment()
        alpha = math.atan2(yb - ya, xb - xa)
        self.cross_track_m = -(x - xa) * math.sin(alpha) + (y - ya) * math.cos(alpha)
        length = math.hypot(xb - xa, yb - ya)
        along = (x - xa) * math.cos(alpha) + (y - ya) * math.sin(alpha)
        self.to_go_m = length - along
        self.turn_rad = self._turn_after(self.index)
        heading = alpha + math.atan(-self.cross_track_m / self.lookahead)
        depth = None if zb is None else -zb
        return heading, depth, self.done

    def _turn_after(self, index: int) -> float:
        """The course change at waypoint ``index`` (0 at the last)."""
        if index + 1 >= len(self.path):
            return 0.0
        (xa, ya, _), (xb, yb, _), (xc, yc, _) = self.path[index - 1:index + 2]
        before = math.atan2(yb - ya, xb - xa)
        after = math.atan2(yc - yb, xc - xb)
        return abs(math.atan2(math.sin(after - before), math.cos(after - before)))


def distance_to_polyline(points_xy: np.ndarray, path_xy: np.ndarray) -> np.ndarray:
    """The distance of each point to the nearest point of the polyline ``path_xy`` (n, 2)."""
    points_xy = np.asarray(points_xy, dtype=float)
    path_xy = np.asarray(path_xy, dtype=float)
    best = np.full(len(points_xy), np.inf)
    for a, b in zip(path_xy[:-1], path_xy[1:], strict=True):
        ab = b - a
        length2 = float(ab @ ab)
        t = np.zeros(len(points_xy)) if length2 == 0 else np.clip(
            (points_xy - a) @ ab / length2, 0.0, 1.0)
        nearest = a + t[:, None] * ab
        best = np.minimum(best, np.linalg.norm(points_xy - nearest, axis=1))
    return best


def corner_speed(cruise_m_s: float, to_go_m: float, turn_rad: float, heading_error_rad: float,
                 decel_m_s2: float, turn_speed_m_s: float = 0.0,
                 aligned_rad: float = math.radians(30.0)) -> float:
    """The speed to ask for: the cruise speed, less before a turn of more than 30° (what the
    vehicle can brake from at ``decel_m_s2`` over the distance to go, plus ``turn_speed``), and
    less while the heading is off the course (falling linearly to 0 at ``aligned_rad``): a
    sharp corner is a stop, a turn in place and a start."""
    speed = cruise_m_s
    if turn_rad > SHARP_TURN_RAD:
        speed = min(speed, turn_speed_m_s + math.sqrt(2 * decel_m_s2 * max(to_go_m, 0.0)))
    alignment = max(1.0 - abs(heading_error_rad) / aligned_rad, 0.0)
    return speed * alignment
