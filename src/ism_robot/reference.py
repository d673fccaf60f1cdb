"""Reference trajectories: the per-joint trapezoidal velocity profile (TVP) of the paper."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .kernels.profiles import trapezoid


@dataclass(frozen=True)
class TrapezoidalProfile:
    """Per-joint trapezoidal velocity profile: blend, cruise, blend, then hold.

    Joint j leaves ``q_start[j]`` at ``t_start``, accelerates with constant acceleration for the
    blend time ``t_b``, cruises at ``cruise_speed[j]``, decelerates for ``t_b`` and arrives at
    ``q_end[j]`` at ``t_end[j]``. Before ``t_start`` and after ``t_end`` it holds still.

    Parameters
    ----------
    q_start, q_end
        Shape (n,), rad.
    t_end
        Arrival times, shape (n,), s, after ``t_start``.
    cruise_speed
        Cruise speeds, shape (n,), rad/s: magnitudes (the sign comes from ``q_end - q_start``), or
        signed as the paper prints them, in which case a negative one must point the way. It
        must lie in ``(|dq| / T, 2 |dq| / T]`` with ``T = t_end - t_start`` (a feasible TVP).
    t_start
        Start time, s.

    Notes
    -----
    The blend time is ``t_b = T - |dq| / v_c`` and the blend acceleration ``v_c / t_b``.
    """

    q_start: np.ndarray
    q_end: np.ndarray
    t_end: np.ndarray
    cruise_speed: np.ndarray
    t_start: float = 0.0

    def __post_init__(self) -> None:
        arrays = {}
        for key in ("q_start", "q_end", "t_end", "cruise_speed"):
            arrays[key] = np.asarray(getattr(self, key), dtype=float)
            object.__setattr__(self, key, arrays[key])
        n = arrays["q_start"].shape
        for key, value in arrays.items():
            if value.ndim != 1 or value.shape != n:
                raise InputError(f"reference: '{key}' must have shape {n}, got {value.shape}")
            if not np.all(np.isfinite(value)):
                raise InputError(f"reference: '{key}' must be finite")
        duration = self.t_end - self.t_start
        if np.any(duration <= 0):
            raise InputError("reference: every 't_end' must be later than 't_start'")
        distance = np.abs(self.q_end - self.q_start)
        speed = np.abs(self.cruise_speed)
        moving = distance > 0
        low, high = distance / duration, 2.0 * distance / duration
        bad = moving & ((speed <= low) | (speed > high * (1 + 1e-12)))
        if np.any(bad):
            j = int(np.flatnonzero(bad)[0])
            raise InputError(
                f"reference: cruise_speed[{j}] = {self.cruise_speed[j]} is infeasible for a TVP from "
                f"{self.q_start[j]} to {self.q_end[j]} in {duration[j]} s; it must lie in "
                f"({low[j]:.6g}, {high[j]:.6g}]"
            )
        # A magnitude, or a signed speed as the paper prints it; a negative one must point the way.
        wrong_way = moving & (self.cruise_speed < 0) & (self.q_end > self.q_start)
        if np.any(wrong_way):
            j = int(np.flatnonzero(wrong_way)[0])
            raise InputError(f"reference: cruise_speed[{j}] has the sign opposite to q_end - q_start")

    @property
    def n(self) -> int:
        """Number of joints."""
        return self.q_start.shape[0]

    @property
    def blend_time(self) -> np.ndarray:
        """Blend (acceleration) time per joint, shape (n,), s; zero for a joint that stays."""
        distance = np.abs(self.q_end - self.q_start)
        speed = np.abs(self.cruise_speed)
        with np.errstate(divide="ignore", invalid="ignore"):
            tb = (self.t_end - self.t_start) - np.where(distance > 0, distance / speed, 0.0)
        return np.where(distance > 0, tb, 0.0)

    @property
    def acceleration(self) -> np.ndarray:
        """Signed blend acceleration per joint, shape (n,), rad/s^2."""
        tb = self.blend_time
        direction = np.sign(self.q_end - self.q_start)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(tb > 0, direction * np.abs(self.cruise_speed) / tb, 0.0)

    def sample(self, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity and acceleration at time(s) ``t``.

        Parameters
        ----------
        t
            Scalar or shape (N,), s.

        Returns
        -------
        q, dq, ddq
            Each shape (n,) for scalar ``t``, else (N, n).
        """
        t_arr = np.asarray(t, dtype=float)
        sampled = trapezoid(np.atleast_1d(t_arr), self.t_start, self.t_end - self.t_start, self.blend_time,
                            self.acceleration, self.q_start, self.q_end)[:, :, 0]  # (3, N, n)
        if t_arr.ndim == 0:
            return sampled[0, 0], sampled[1, 0], sampled[2, 0]
        return sampled[0], sampled[1], sampled[2]


class ProfileBatch:
    """B profiles of the same number of joints, sampled together.

    Parameters
    ----------
    profiles
        The B :class:`TrapezoidalProfile` objects.
    """

    def __init__(self, profiles) -> None:
        profiles = list(profiles)
        self.generic = None
        if not all(isinstance(p, TrapezoidalProfile) for p in profiles):
            self.generic = profiles  # sequences of moves: sampled one by one
            return
        # Campaigns mostly share one reference: sample each distinct profile once.
        keys = [tuple(np.concatenate([p.q_start, p.q_end, p.t_end, p.cruise_speed, [p.t_start]])) for p in profiles]
        distinct = {key: i for i, key in reversed(list(enumerate(keys)))}
        order = sorted(set(distinct.values()))
        self.index = np.array([order.index(distinct[key]) for key in keys])
        unique = [profiles[i] for i in order]
        self.t_start = np.array([[p.t_start] for p in unique])  # (U, 1)
        self.duration = np.stack([p.t_end - p.t_start for p in unique])
        self.tb = np.stack([p.blend_time for p in unique])
        self.a = np.stack([p.acceleration for p in unique])
        self.q0 = np.stack([p.q_start for p in unique])
        self.q1 = np.stack([p.q_end for p in unique])

    def sample(self, t: np.ndarray) -> np.ndarray:
        """q, dq, ddq at times ``t`` (N,), stacked (3, N, B, n): the same numbers as each
        profile's own :meth:`TrapezoidalProfile.sample`."""
        sampled, index = self.sample_distinct(t)
        if np.array_equal(index, np.arange(len(index))):
            return sampled
        return np.take(sampled, index, axis=2)

    @property
    def distinct(self) -> int:
        """Number of distinct profiles (columns of :meth:`sample_distinct`)."""
        return len(self.generic) if self.generic is not None else self.t_start.shape[0]

    def sample_distinct(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The distinct profiles sampled at ``t``: q, dq, ddq stacked (3, N, U, n), and the
        index (B,), profile ``b`` being column ``index[b]`` (campaigns sample a shared reference
        once)."""
        if self.generic is not None:
            samples = [p.sample(t) for p in self.generic]
            return np.stack([np.stack(s) for s in samples], axis=2), np.arange(len(self.generic))
        return trapezoid(np.asarray(t, dtype=float), self.t_start, self.duration, self.tb, self.a, self.q0,
                         self.q1), self.index


class SegmentedProfile:
    """Moves through waypoints, each a per-joint TVP with all joints arriving together.

    Parameters
    ----------
    q_start
        Start, shape (n,).
    waypoints
        Shape (m, n): visited in turn.
    durations
        Shape (m,): time of each move, s (blend time a third of it, so cruise 1.5 x mean speed).
    pause
        Rest at each waypoint, s.
    repeat
        Times the whole sequence is run (each run starts where the last ended).
    t_start
        Start time, s.
    """

    def __init__(self, q_start, waypoints, durations, *, pause: float = 0.0, repeat: int = 1, t_start: float = 0.0):
        q = np.asarray(q_start, dtype=float)
        points = np.asarray(waypoints, dtype=float)
        if points.ndim != 2 or points.shape[1] != q.shape[0]:
            raise InputError(f"reference: 'waypoints' must have shape (m, {q.shape[0]}), got {points.shape}")
        self.moves: list[TrapezoidalProfile] = []
        t = float(t_start)
        for _ in range(int(repeat)):
            for target, duration in zip(points, np.asarray(durations, dtype=float)):
                speed = 1.5 * np.abs(target - q) / duration
                self.moves.append(TrapezoidalProfile(q_start=q, q_end=target, t_end=np.full(q.shape, t + duration),
                                                     cruise_speed=speed, t_start=t))
                q, t = target, t + duration + pause
        self.q_start = np.asarray(q_start, dtype=float)
        self.t_start = float(t_start)
        self.end_time = t

    @property
    def n(self) -> int:
        return self.q_start.shape[0]

    @property
    def blend_time(self) -> np.ndarray:
        """The shortest blend of any move, per joint (for the design of mu)."""
        return np.min([m.blend_time for m in self.moves], axis=0)

    def sample(self, t):
        """Position, velocity, acceleration at time(s) ``t``: the move in progress, or rest."""
        t_arr = np.asarray(t, dtype=float)
        ts = np.atleast_1d(t_arr)
        q = np.tile(self.q_start, (ts.size, 1))
        dq, ddq = np.zeros_like(q), np.zeros_like(q)
        for move in self.moves:
            after = ts >= move.t_start
            if after.any():
                mq, mdq, mddq = move.sample(ts[after])
                q[after], dq[after], ddq[after] = mq, mdq, mddq
        if t_arr.ndim == 0:
            return q[0], dq[0], ddq[0]
        return q, dq, ddq
