"""Batched constant-velocity Kalman filter for 3D multi-object tracking (AB3DMOT's motion model), numpy only.

All tracks of one tracker are filtered at once: the states are one ``(T, D)`` array and the covariances one
``(T, D, D)`` array, so predict and update are a handful of batched numpy operations whatever the number of
tracks.

**State and measurement** (frames as in :mod:`runtime.boxes`: LiDAR/world frame, x forward, y left, z up;
metres, radians, seconds):

* ``mode="3d"`` (AB3DMOT): state ``(x, y, z, yaw, l, w, h, vx, vy, vz)`` (D = 10), measurement
  ``(x, y, z, yaw, l, w, h)`` (M = 7). ``(x, y, z)`` is the box centre, velocities are in **m/s**.
* ``mode="2d"`` (ground plane): state ``(x, y, yaw, l, w, vx, vy)`` (D = 7), measurement
  ``(x, y, yaw, l, w)`` (M = 5). The box centre height and the box height are not filtered (the tracker keeps
  a running mean of the matched detections' values).

The measurement matrix is ``H = [I_M 0]``; this module exploits it (``H P H^T`` is a slice of ``P``), which is
exact: products with H's 0/1 entries involve no rounding.

**Time.** The transition is ``F(dt)``: identity plus ``dt`` on the position-velocity couplings, with ``dt`` the
real time (s) since the previous step, so a dropped sweep (``dt`` twice the frame period) is simply a longer
prediction. The process noise is ``Q(dt) = Q_nominal * dt / dt_nominal``: the preset's per-frame noise at the
nominal frame period, growing linearly with the elapsed time (a random walk; ``dt = 0`` predicts nothing and
adds no noise). At ``dt = dt_nominal`` the filter is AB3DMOT's (up to rounding).

**Noise presets** (:data:`NOISE_PRESETS`) are written in AB3DMOT's units, i.e. per frame with velocities in
metres **per frame** at the nominal frame period. :func:`noise_matrices` converts them to the state above
(velocities in m/s) by the change of variables ``v_s = v_frame / dt_nominal``, which leaves the filter's
estimates unchanged. ``"ab3dmot"`` is the original AB3DMOT code (Weng et al., IROS 2020):
``P0 = diag(10 x 7, 10000 x 3)``, ``Q = diag(1 x 7, 0.01 x 3)``, ``R = I_7`` (still its pedestrian setting);
``"ab3dmot_r10"`` is the variant AB3DMOT's code suggests for noisy detections (``R = 10 I_7``).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Mapping

import numpy as np

__all__ = [
    "STATE_3D",
    "STATE_2D",
    "KalmanNoise",
    "NOISE_PRESETS",
    "noise_matrices",
    "wrap_angle",
    "BatchedKalman",
]

#: State components of the two modes (order of the state vector).
STATE_3D = ("x", "y", "z", "yaw", "l", "w", "h", "vx", "vy", "vz")
STATE_2D = ("x", "y", "yaw", "l", "w", "vx", "vy")
#: Indices of the 3D state kept in the 2D state, and of the 3D measurement kept in the 2D measurement.
_STATE_2D_FROM_3D = np.array([0, 1, 3, 4, 5, 7, 8])
_MEAS_2D_FROM_3D = np.array([0, 1, 3, 4, 5])
#: ``mode -> (D, M, yaw index, position slice, velocity slice)``.
_LAYOUT = {
    "3d": (10, 7, 3, slice(0, 3), slice(7, 10)),
    "2d": (7, 5, 2, slice(0, 2), slice(5, 7)),
}


def wrap_angle(angle: np.ndarray | float) -> np.ndarray:
    """Wrap radians into ``[-pi, pi)`` (elementwise)."""
    a = np.asarray(angle, dtype=np.float64)
    return a - np.floor(a / (2 * np.pi) + 0.5) * (2 * np.pi)


@dataclass(frozen=True)
class KalmanNoise:
    """Noise of the 3D constant-velocity model in AB3DMOT's per-frame units.

    Attributes:
        p0: ``(10, 10)`` initial state covariance, state order :data:`STATE_3D`; velocity entries in
            (m / frame)^2.
        q: ``(10, 10)`` process noise added per frame of ``dt_nominal`` seconds (same units as ``p0``).
        r: ``(7, 7)`` measurement noise of ``(x, y, z, yaw, l, w, h)`` (m^2, rad^2).
        description: where the values come from.
    """

    p0: np.ndarray
    q: np.ndarray
    r: np.ndarray
    description: str = ""

    def __post_init__(self) -> None:
        for name, shape in (("p0", (10, 10)), ("q", (10, 10)), ("r", (7, 7))):
            m = np.array(getattr(self, name), dtype=np.float64)
            if m.shape != shape:
                raise ValueError(f"KalmanNoise.{name}: expected shape {shape}, got {m.shape}")
            if not np.allclose(m, m.T):
                raise ValueError(f"KalmanNoise.{name}: must be symmetric")
            m.setflags(write=False)
            object.__setattr__(self, name, m)

    @classmethod
    def diagonal(cls, p0: list[float], q: list[float], r: list[float], description: str = "") -> "KalmanNoise":
        """Build from the diagonals (10, 10 and 7 values)."""
        return cls(np.diag(np.asarray(p0, float)), np.diag(np.asarray(q, float)), np.diag(np.asarray(r, float)),
                   description)


#: Named noise presets (AB3DMOT per-frame units, see the module docstring).
NOISE_PRESETS: Mapping[str, KalmanNoise] = MappingProxyType({
    "ab3dmot": KalmanNoise.diagonal(
        [10.0] * 7 + [10000.0] * 3, [1.0] * 7 + [0.01] * 3, [1.0] * 7,
        "AB3DMOT (Weng et al., IROS 2020) code: P0 = diag(10 x 7, 10000 x 3), Q = diag(1 x 7, 0.01 x 3), R = I"),
    "ab3dmot_r10": KalmanNoise.diagonal(
        [10.0] * 7 + [10000.0] * 3, [1.0] * 7 + [0.01] * 3, [10.0] * 7,
        "AB3DMOT with the code's suggested R = 10 I for noisy detections"),
})


def noise_matrices(noise: KalmanNoise | str, mode: str, dt_nominal: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(P0, Q_nominal, R)`` of ``mode`` in the filter's units (velocities in m/s).

    ``noise`` is a :class:`KalmanNoise` or a :data:`NOISE_PRESETS` name; ``dt_nominal`` (s) is the frame period
    its per-frame values refer to. In 2D mode the rows/columns of z, h and vz are dropped.
    """
    if isinstance(noise, str):
        if noise not in NOISE_PRESETS:
            raise ValueError(f"unknown Kalman noise preset {noise!r}; known: {sorted(NOISE_PRESETS)}")
        noise = NOISE_PRESETS[noise]
    if mode not in _LAYOUT:
        raise ValueError(f"mode={mode!r}: expected one of {sorted(_LAYOUT)}")
    if not dt_nominal > 0:
        raise ValueError(f"dt_nominal={dt_nominal!r}: must be > 0 s")
    s = np.ones(10)
    s[7:] = 1.0 / dt_nominal  # v [m/s] = v [m/frame] / dt_nominal
    p0 = noise.p0 * s[:, None] * s[None, :]
    q = noise.q * s[:, None] * s[None, :]
    r = np.array(noise.r)
    if mode == "2d":
        p0 = p0[np.ix_(_STATE_2D_FROM_3D, _STATE_2D_FROM_3D)]
        q = q[np.ix_(_STATE_2D_FROM_3D, _STATE_2D_FROM_3D)]
        r = r[np.ix_(_MEAS_2D_FROM_3D, _MEAS_2D_FROM_3D)]
    return p0, q, r


@dataclass
class BatchedKalman:
    """Constant-velocity Kalman filters of ``T`` tracks, stored as ``x (T, D)`` and ``P (T, D, D)``.

    Rows are tracks; :meth:`initiate` appends, :meth:`keep` removes, :meth:`predict` advances all of them and
    :meth:`update` corrects a subset. The yaw component of ``x`` is kept in ``[-pi, pi)``.
    """

    mode: str
    noise: KalmanNoise | str
    dt_nominal: float
    x: np.ndarray = field(init=False, repr=False)
    P: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.p0, self.q_nominal, self.r = noise_matrices(self.noise, self.mode, self.dt_nominal)  # checks mode
        self.dim, self.meas_dim, self.yaw_index, self._pos, self._vel = _LAYOUT[self.mode]
        self._pv_rows = np.arange(self._pos.start, self._pos.stop)  # (position, velocity) entries of F
        self._pv_cols = np.arange(self._vel.start, self._vel.stop)
        # With diagonal P0, Q and R, F couples each position only with its own velocity, so the measured block of
        # every P (and S = H P H^T + R) stays exactly diagonal: S^-1 is 1 / diag(S), bit for bit what a general
        # inverse gives for a diagonal matrix, without LAPACK's per-call cost.
        self._diagonal_s = all(np.count_nonzero(m - np.diag(np.diag(m))) == 0
                               for m in (self.p0, self.q_nominal, self.r))
        self._r_diag = np.diag(self.r).copy()
        self._meas = np.arange(self.meas_dim)
        self.x = np.zeros((0, self.dim))
        self.P = np.zeros((0, self.dim, self.dim))
        self._by_dt: dict[float, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}  # dt -> (F, F^T, Q)

    def __len__(self) -> int:
        return len(self.x)

    def transition(self, dt: float) -> np.ndarray:
        """``F(dt)``, ``(D, D)``: identity with ``dt`` (s) at (position, velocity)."""
        F = np.eye(self.dim)
        F[self._pv_rows, self._pv_cols] = dt
        return F

    def initiate(self, z: np.ndarray) -> None:
        """Append one track per measurement row ``z (N, M)``: state ``(z, 0 velocity)``, covariance ``P0``."""
        n = len(z)
        if n == 0:
            return
        x0 = np.zeros((n, self.dim))
        x0[:, : self.meas_dim] = z
        x0[:, self.yaw_index] = wrap_angle(x0[:, self.yaw_index])
        p0 = np.empty((n, self.dim, self.dim))
        p0[:] = self.p0
        self.x = np.concatenate([self.x, x0]) if len(self.x) else x0
        self.P = np.concatenate([self.P, p0]) if len(self.P) else p0

    def keep(self, mask: np.ndarray) -> None:
        """Keep only the tracks where ``mask`` (T,) is True."""
        self.x = self.x[mask]
        self.P = self.P[mask]

    def predict(self, dt: float) -> None:
        """Advance every track by ``dt`` >= 0 seconds: ``x = F x``, ``P = F P F^T + Q_nominal dt / dt_nominal``."""
        if not dt >= 0.0 or dt == np.inf:
            raise ValueError(f"dt={dt!r}: expected a finite time step >= 0 s")
        if len(self.x) == 0 or dt == 0.0:
            return
        mats = self._by_dt.get(dt)
        if mats is None:  # F and Q depend on dt only; sweeps come at one rate, timestamps differ by rounding
            if len(self._by_dt) >= 8:
                self._by_dt.clear()
            F = self.transition(dt)
            mats = self._by_dt[dt] = (F, F.T.copy(), self.q_nominal * (dt / self.dt_nominal))
        F, Ft, Q = mats
        self.x = self.x @ Ft
        self.P = F @ self.P @ Ft + Q

    def innovation_inv(self, idx: np.ndarray | None = None) -> np.ndarray:
        """``S^-1 = (H P H^T + R)^-1`` of the tracks ``idx`` (None: all), from the current ``P``: ``(K, M)``, the
        diagonal, when :attr:`diagonal_s` (diagonal noise: S is exactly diagonal), else ``(K, M, M)``."""
        return self._s_inv(self.P if idx is None else self.P[idx])

    @property
    def diagonal_s(self) -> bool:
        """True when every ``S`` is diagonal (diagonal P0, Q and R), and :meth:`innovation_inv` gives diagonals."""
        return self._diagonal_s

    def _s_inv(self, P: np.ndarray) -> np.ndarray:
        """``(H P H^T + R)^-1`` of the covariances ``P (K, D, D)`` (see :meth:`innovation_inv`)."""
        if not self._diagonal_s:
            m = self.meas_dim
            return np.linalg.inv(P[:, :m, :m] + self.r)
        i = self._meas
        return 1.0 / (P[:, i, i] + self._r_diag)

    def update(self, idx: np.ndarray, z: np.ndarray, s_inv: np.ndarray | None = None) -> None:
        """Correct tracks ``idx (K,)`` with measurements ``z (K, M)`` (``s_inv``: their :meth:`innovation_inv`,
        when the caller already has it from this ``P``).

        ``z`` is used as given: the innovation is ``z - H x`` without angle wrapping, so the caller makes the
        yaw of ``z`` consistent with the predicted yaw first (orientation correction, see
        :mod:`runtime.tracker`). ``K = P H^T (H P H^T + R)^-1``, ``x += K (z - H x)``, ``P = (I - K H) P``;
        the yaw of the result is wrapped into ``[-pi, pi)``.
        """
        if len(idx) == 0:
            return
        m = self.meas_dim
        x, P = self.x[idx], self.P[idx]
        if s_inv is None:
            s_inv = self._s_inv(P)
        # K = P H^T S^-1, (K, D, M); with a diagonal S the product is a column scaling (the same numbers)
        gain = P[:, :, :m] * s_inv[:, None, :] if s_inv.ndim == 2 else P[:, :, :m] @ s_inv
        x += (gain @ (z - x[:, :m])[:, :, None])[:, :, 0]
        P -= gain @ P[:, :m, :]  # (I - K H) P = P - K (H P)
        x[:, self.yaw_index] = wrap_angle(x[:, self.yaw_index])
        self.x[idx] = x
        self.P[idx] = P
