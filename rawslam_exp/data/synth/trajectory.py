"""Smooth handheld trajectory (continuous in time, so motion-blur sub-frames and IMU derivatives are exact).

The camera walks an ellipse around the room's centre at ``speed_mps`` (slowly varying), at about eye height,
looking at a gaze point that drifts over the table and the objects around it; hand tremor adds a few
millimetres and a fraction of a degree of smooth jitter (sums of sinusoids of 0.4–2 Hz with random phases).
Poses are camera-to-world with OpenCV camera axes (x right, y down, z forward); world z is up.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from .params import SynthParams

GRAVITY = np.array([0.0, 0.0, -9.81])


class HandheldTrajectory:
    """``traj(t)`` → (N, 4, 4) camera-to-world poses at times ``t`` (s); parameters drawn once from ``rng``."""

    def __init__(self, p: SynthParams, rng: np.random.Generator, target=(0.0, 0.0, 0.0)):
        self.p = p
        start = p.path_start_deg if p.path_start_deg is not None else rng.uniform(0, 360)
        self.theta0 = math.radians(start)
        self.direction = 1.0 if rng.uniform() < 0.5 else -1.0
        r_mean = 0.5 * (p.path_radius_x_m + p.path_radius_y_m)
        self.omega = p.speed_mps / r_mean  # rad/s along the ellipse
        self.f_speed = rng.uniform(0.08, 0.15)
        self.ph_speed = rng.uniform(0, 2 * math.pi)
        self.target = np.asarray(target, float)
        self.wander = [(rng.uniform(0.04, 0.09), rng.uniform(0, 2 * math.pi)) for _ in range(3)]
        self.bob = (rng.uniform(0.1, 0.2), rng.uniform(0, 2 * math.pi))
        # hand tremor: 3 sinusoids per axis, position (m) and rotation vector (rad)
        freqs = np.array([0.45, 0.95, 1.8])
        amps = np.array([1.0, 0.5, 0.25])
        self.jit_f = freqs
        self.jit_a = amps / amps.sum()
        self.jit_ph_pos = rng.uniform(0, 2 * math.pi, size=(3, 3))
        self.jit_ph_rot = rng.uniform(0, 2 * math.pi, size=(3, 3))

    def _theta(self, t):
        p = self.p
        w = 2 * math.pi * self.f_speed
        # θ' = ω (1 + a cos(w t + φ)) — a smoothly varying walking speed
        return self.theta0 + self.direction * self.omega * (
            t + p.speed_variation / w * (np.sin(w * t + self.ph_speed) - math.sin(self.ph_speed)))

    def _jitter(self, t, phases, amp):
        arg = 2 * math.pi * self.jit_f[None, None, :] * t[:, None, None] + phases[None]
        return amp * (self.jit_a[None, None, :] * np.sin(arg)).sum(-1)  # (N, 3)

    def positions(self, t) -> np.ndarray:
        p = self.p
        t = np.atleast_1d(np.asarray(t, float))
        th = self._theta(t)
        bob_f, bob_ph = self.bob
        pos = np.stack([p.path_radius_x_m * np.cos(th), p.path_radius_y_m * np.sin(th),
                        p.path_height_m + 0.05 * np.sin(2 * math.pi * bob_f * t + bob_ph)], axis=-1)
        return pos + self._jitter(t, self.jit_ph_pos, p.jitter_pos_m)

    def gaze(self, t) -> np.ndarray:
        p = self.p
        t = np.atleast_1d(np.asarray(t, float))
        (f1, a1), (f2, a2), (f3, a3) = self.wander
        g = np.stack([p.look_wander_m * np.sin(2 * math.pi * f1 * t + a1),
                      0.7 * p.look_wander_m * np.sin(2 * math.pi * f2 * t + a2),
                      np.full_like(t, p.look_target_z_m) + 0.12 * np.sin(2 * math.pi * f3 * t + a3)], axis=-1)
        return g + np.array([self.target[0], self.target[1], 0.0])

    def __call__(self, t) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, float))
        pos = self.positions(t)
        z = self.gaze(t) - pos
        z /= np.linalg.norm(z, axis=-1, keepdims=True)
        up = np.array([0.0, 0.0, 1.0])
        x = np.cross(z, up)
        x /= np.linalg.norm(x, axis=-1, keepdims=True)
        y = np.cross(z, x)  # points down in the world
        R = np.stack([x, y, z], axis=-1)  # columns: camera axes in world coordinates
        rot_jit = self._jitter(t, self.jit_ph_rot, math.radians(self.p.jitter_rot_deg))
        R = R @ Rotation.from_rotvec(rot_jit).as_matrix()
        T = np.tile(np.eye(4), (len(t), 1, 1))
        T[:, :3, :3] = R
        T[:, :3, 3] = pos
        return T


def frame_times(p: SynthParams) -> np.ndarray:
    """Frame timestamps (s): frame i is exposed around i / fps (its GT pose is the mid-exposure pose)."""
    return np.arange(p.n_frames) / p.fps


def imu_samples(traj: HandheldTrajectory, times: np.ndarray, fps: float, h: float = 1e-3) -> np.ndarray:
    """(N, 7) ideal IMU per frame: dt, accelerometer xyz (m/s², specific force in the camera frame, gravity
    included), gyroscope xyz (rad/s, camera frame) — central differences of the continuous trajectory."""
    times = np.asarray(times, float)
    Tm, T0, Tp = traj(times - h), traj(times), traj(times + h)
    acc_w = (Tp[:, :3, 3] - 2 * T0[:, :3, 3] + Tm[:, :3, 3]) / h**2
    R0 = T0[:, :3, :3]
    f_body = np.einsum("nji,nj->ni", R0, acc_w - GRAVITY[None])  # Rᵀ (a − g)
    dR = np.einsum("nji,njk->nik", Tm[:, :3, :3], Tp[:, :3, :3])  # R(t−h)ᵀ R(t+h)
    gyro = Rotation.from_matrix(dR).as_rotvec() / (2 * h)
    dt = np.full(len(times), 1.0 / fps)
    return np.concatenate([dt[:, None], f_body, gyro], axis=1)


def motion_stats(c2w: np.ndarray) -> dict[str, float]:
    """Per-frame translation (cm) and rotation (deg) statistics and the path length (m) of a pose sequence."""
    c2w = np.asarray(c2w)
    dt = np.linalg.norm(np.diff(c2w[:, :3, 3], axis=0), axis=1)
    rel = np.einsum("nji,njk->nik", c2w[:-1, :3, :3], c2w[1:, :3, :3])
    ang = np.degrees(np.linalg.norm(Rotation.from_matrix(rel).as_rotvec(), axis=1))
    return {"trans_mean_cm": float(dt.mean() * 100), "trans_max_cm": float(dt.max() * 100),
            "rot_mean_deg": float(ang.mean()), "rot_max_deg": float(ang.max()), "path_m": float(dt.sum())}
