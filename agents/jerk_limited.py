"""A jerk-limited reference generator: smooth set points with bounded velocity, acceleration and jerk.

The paper's set points jump when a corner enters or leaves the SHS (§VII): the
cascade then sees a step in its position error and shakes phi and theta. Here
each UAV's set point is the state (p, v, a) of a triple integrator driven by a
piecewise-constant jerk j, integrated exactly over the control period dt:

    p+ = p + v dt + a dt^2/2 + j dt^3/6,   v+ = v + a dt + j dt^2/2,   a+ = a + j dt.

Per axis, the state stays inside the box |v| <= V, |a| <= A, and every step's
jerk satisfies |j| <= J. The jerk is the one a nested-saturation law asks for
(v_d = v_goal + sat_V(kp e), a_d = sat_A(kv (v_d - v)), j = ka (a_d - a)),
projected onto the interval of jerks that keeps the state admissible:

- acceleration: a + j dt in [-A, A];
- velocity: the largest velocity reachable while braking the acceleration to
  zero at full jerk, `v_peak = v+ + a+|a+|/(2J) + sign(a+) J dt^2/8` (the last
  term bounds the discrete braking's extra drift), stays in [-V, V].

Both constraints are monotone in j, so the admissible jerks form an interval,
and its ends have a closed form. With a1 = a + j dt and c0 = v + a dt/2,

    v_peak(a1) = c0 + (dt/2) a1 + a1|a1|/(2J) + sign(a1) J dt^2/8,

a quadratic on each side of a1 = 0, increasing on both, with an upward jump of
J dt^2/4 at 0 (numpy's sign(0) = 0 puts v_peak(0) = c0 mid-jump). The largest
a1 >= 0 with v_peak <= V solves x^2 + J dt x = 2 J r, r = V - c0 - J dt^2/8,
taken as x = 4 J r / (J dt + sqrt(J^2 dt^2 + 8 J r)) (no cancellation), and
x = 0 when r < 0. The upper end is then j = (x - a)/dt, clipped to hi and never
below the braking jerk. No end on the a1 < 0 branch is needed: an end there
lies below the a1 the braking jerk reaches (a1 = 0 when |a| <= J dt; otherwise
the reachable a1 all share a's sign and the brake gives the one nearest 0), so
the braking jerk wins; and when r < 0 with a1 = 0 reachable, x = 0 is the
braking jerk itself. So the result is the one the bisection this replaced
converged to, a1 = 0 included. The lower end is the mirror image (v_peak - c0
is odd in a1): the same root with c0 -> -c0, negated.

The interval is never empty: the braking jerk clip(-a/dt, -J, J) keeps v_peak
where it was (the invariant), so an admissible state stays admissible whatever
the goal does.

A reference may carry a second, faster set of bounds (`fast`) used row by row
(a UAV outside the sector hurries in). A row that stops hurrying aims with
the slow bounds (v_d within V, a_d within A) but keeps the fast box as its
admissible set until its state fits the slow one (|a| <= A and the braking
peak within V (1 + `SLOW_FIT`)): the fast bounds hold every step, and the
slow ones from then on (within the fit's tolerance; a state that fits only
within it can only brake, by the invariant above, so it never speeds up).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

#: Relative slack on V with which a state leaving the fast bounds counts as inside the slow box
#: (it approaches V from above exponentially, so it would never get there exactly).
SLOW_FIT = 1e-3


@dataclass(frozen=True)
class JerkLimits:
    """Per-axis bounds of the reference and the gains of its tracking law."""

    max_velocity: float = 3.0  #: V, m/s
    max_acceleration: float = 2.5  #: A, m/s^2
    max_jerk: float = 6.0  #: J, m/s^3
    kp: float = 1.2  #: 1/s, position error -> velocity
    kv: float = 3.0  #: 1/s, velocity error -> acceleration
    ka: float = 8.0  #: 1/s, acceleration error -> jerk

    def __post_init__(self) -> None:
        for name in ("max_velocity", "max_acceleration", "max_jerk", "kp", "kv", "ka"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ValueError(f"JerkLimits.{name} must be finite and > 0, got {v!r}")


def _peak_velocity(v: np.ndarray, a: np.ndarray, j: np.ndarray, dt: float, J: np.ndarray | float) -> np.ndarray:
    """The velocity reached after this step's jerk j and a full-jerk braking of the acceleration."""
    v1 = v + a * dt + 0.5 * j * dt * dt
    a1 = a + j * dt
    return v1 + a1 * np.abs(a1) / (2.0 * J) + np.sign(a1) * J * dt * dt / 8.0


def _largest_positive_acceleration(c0: np.ndarray, bound: np.ndarray | float, dt: float,
                                   J: np.ndarray | float) -> np.ndarray:
    """The largest a1 >= 0 with c0 + (dt/2) a1 + a1^2/(2J) + J dt^2/8 <= bound, 0 if none (module docstring)."""
    r = np.maximum(bound - c0 - J * dt * dt / 8.0, 0.0)
    jdt = J * dt
    return 4.0 * J * r / (jdt + np.sqrt(jdt * jdt + 8.0 * J * r))


def admissible_jerk(
    v: np.ndarray, a: np.ndarray, wanted: np.ndarray, dt: float, limits: JerkLimits
) -> np.ndarray:
    """The jerk nearest `wanted` (elementwise) that keeps |a| <= A and v_peak in [-V, V] (module docstring)."""
    return _admissible(v, a, wanted, dt, limits.max_velocity, limits.max_acceleration, limits.max_jerk)


def _admissible(v: np.ndarray, a: np.ndarray, wanted: np.ndarray, dt: float,
                V: np.ndarray | float, A: np.ndarray | float, J: np.ndarray | float) -> np.ndarray:
    """`admissible_jerk` with bounds that may differ per element (broadcast against v)."""
    lo = np.maximum(-J, (-A - a) / dt)
    hi = np.minimum(J, (A - a) / dt)
    brake = np.clip(-a / dt, -J, J)
    c0 = v + 0.5 * a * dt  # v_peak at a1 = 0
    # Largest admissible jerk: hi if it keeps v_peak <= V, else the root, never below the brake.
    up = (_largest_positive_acceleration(c0, V, dt, J) - a) / dt
    top = np.where(_peak_velocity(v, a, hi, dt, J) <= V, hi, np.maximum(brake, np.minimum(up, hi)))
    # Smallest admissible jerk: the mirror image (v_peak - c0 is odd in a1).
    down = (-_largest_positive_acceleration(-c0, V, dt, J) - a) / dt
    bottom = np.where(_peak_velocity(v, a, lo, dt, J) >= -V, lo, np.minimum(brake, np.maximum(down, lo)))
    return np.clip(wanted, bottom, np.maximum(bottom, top))


class JerkLimitedReference:
    """K independent 3-D references (p, v, a), each axis bounded by `limits` (module docstring)."""

    def __init__(self, limits: JerkLimits, dt: float, fast: JerkLimits | None = None) -> None:
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be finite and > 0, got {dt!r}")
        if fast is not None:
            for name in ("max_velocity", "max_acceleration", "max_jerk"):
                if getattr(fast, name) < getattr(limits, name):
                    raise ValueError(f"the fast bounds must contain the slow ones: fast {name} = "
                                     f"{getattr(fast, name)} < {getattr(limits, name)}")
        self.limits = limits
        self.fast = fast
        self.dt = float(dt)
        self.position: np.ndarray | None = None
        self.velocity: np.ndarray | None = None
        self.acceleration: np.ndarray | None = None
        self.jerk: np.ndarray | None = None

    def start(self, position: np.ndarray, velocity: np.ndarray) -> None:
        """Start at the UAVs' state; the velocity is clipped into the (slow) box, the acceleration is 0."""
        p = np.array(position, dtype=np.float64)
        if p.ndim != 2 or not np.isfinite(p).all():
            raise ValueError(f"position must be a finite (K, D) array, got shape {p.shape}")
        V = self.limits.max_velocity
        self.position = p
        self.velocity = np.clip(np.asarray(velocity, dtype=np.float64).reshape(p.shape), -V, V)
        self.acceleration = np.zeros_like(p)
        self.jerk = np.zeros_like(p)

    def step(self, goal: np.ndarray, goal_velocity: np.ndarray, hurry: np.ndarray | None = None,
             aim: Callable[[np.ndarray], np.ndarray] | None = None) -> None:
        """Advance one control period towards `goal` (K, D) moving at `goal_velocity` (K, D) or (D,).

        `hurry` (K,) bool: the rows that use the `fast` bounds this step (ignored without them).
        `aim` maps the (K, D) velocity the law aims for, v_d, to the one to aim for instead
        (`agents.reference_fence`); the bounds hold whatever it returns.
        """
        if self.position is None:
            raise RuntimeError("JerkLimitedReference.step before start")
        dt = self.dt
        p, v, a = self.position, self.velocity, self.acceleration
        (V, A, kp, kv, ka), (V_ok, A_ok, J_ok) = self._bounds(v, a, hurry)
        vg = np.broadcast_to(np.asarray(goal_velocity, dtype=np.float64), p.shape)
        v_d = np.clip(vg + np.clip(kp * (goal - p), -V, V), -V, V)
        if aim is not None:
            v_d = aim(v_d)
        a_d = np.clip(kv * (v_d - v), -A, A)
        j = _admissible(v, a, ka * (a_d - a), dt, V_ok, A_ok, J_ok)
        self.position = p + v * dt + 0.5 * a * dt**2 + j * dt**3 / 6.0
        self.velocity = v + a * dt + 0.5 * j * dt**2
        self.acceleration = a + j * dt
        self.jerk = j

    def _bounds(self, v: np.ndarray, a: np.ndarray, hurry: np.ndarray | None
                ) -> tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...]]:
        """((V, A, kp, kv, ka) to aim with, (V, A, J) of the admissible box), broadcastable to v.

        Hurried rows aim and stay with the fast bounds; a row that is not hurried
        aims with the slow ones and keeps the fast box until it fits the slow one.
        """
        lim = self.limits
        slow_aim = tuple(np.float64(x) for x in (lim.max_velocity, lim.max_acceleration, lim.kp, lim.kv, lim.ka))
        slow_box = tuple(np.float64(x) for x in (lim.max_velocity, lim.max_acceleration, lim.max_jerk))
        if self.fast is None or hurry is None:
            return slow_aim, slow_box
        fast = self.fast
        rows = np.asarray(hurry, dtype=bool).reshape((-1,) + (1,) * (v.ndim - 1))
        J = lim.max_jerk
        peak = _peak_velocity(v, a, np.clip(-a / self.dt, -J, J), self.dt, J)
        fits = (np.abs(a) <= lim.max_acceleration) & (np.abs(peak) <= lim.max_velocity * (1.0 + SLOW_FIT))
        wide = rows | ~fits.reshape(fits.shape[0], -1).all(axis=1).reshape(rows.shape)
        fast_aim = (fast.max_velocity, fast.max_acceleration, fast.kp, fast.kv, fast.ka)
        fast_box = (fast.max_velocity, fast.max_acceleration, fast.max_jerk)
        aim = tuple(np.where(rows, f, s) for f, s in zip(fast_aim, slow_aim))
        box = tuple(np.where(wide, f, s) for f, s in zip(fast_box, slow_box))
        return aim, box
