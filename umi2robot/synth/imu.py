"""IMU synthesis from a ground-truth pose trajectory: specific force and angular rate in the IMU frame,
with white noise and bias random walk (continuous-time densities, as Kalibr writes them)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.spatial.transform import Rotation

GRAVITY = np.array([0.0, 0.0, -9.81])  # world frame, z up


@dataclass(frozen=True)
class ImuNoise:
    accel_noise_density: float = 2.0e-3  # m/s^2/sqrt(Hz)
    gyro_noise_density: float = 1.7e-4  # rad/s/sqrt(Hz)
    accel_random_walk: float = 3.0e-3  # m/s^3/sqrt(Hz)
    gyro_random_walk: float = 2.0e-5  # rad/s^2/sqrt(Hz)
    rate: float = 200.0  # Hz


PoseFn = Callable[[np.ndarray], tuple[np.ndarray, Rotation]]  # times → positions (N, 3), rotations (world ← imu)


def true_imu(pose_at: PoseFn, t: np.ndarray, h: float = 1e-3) -> dict[str, np.ndarray]:
    """Noise-free accelerometer (specific force) and gyroscope at times t, plus world velocity."""
    p_minus, r_minus = pose_at(t - h)
    p_0, r_0 = pose_at(t)
    p_plus, r_plus = pose_at(t + h)
    acc_world = (p_plus - 2 * p_0 + p_minus) / (h * h)
    vel_world = (p_plus - p_minus) / (2 * h)
    gyro = (r_minus.inv() * r_plus).as_rotvec() / (2 * h)  # body rate, in the IMU frame
    accel = r_0.inv().apply(acc_world - GRAVITY)
    return {"accel": accel, "gyro": gyro, "velocity": vel_world, "position": p_0, "rotation": r_0}


def add_noise(rng: np.random.Generator, accel: np.ndarray, gyro: np.ndarray, noise: ImuNoise):
    """Measured = true + bias (random walk from a random start) + white noise; returns (accel, gyro, biases)."""
    n, dt = len(accel), 1.0 / noise.rate
    bias_a = rng.normal(0, 0.02, 3) + np.cumsum(rng.normal(0, noise.accel_random_walk * np.sqrt(dt), (n, 3)), axis=0)
    bias_g = rng.normal(0, 0.002, 3) + np.cumsum(rng.normal(0, noise.gyro_random_walk * np.sqrt(dt), (n, 3)), axis=0)
    white_a = rng.normal(0, noise.accel_noise_density / np.sqrt(dt), (n, 3))
    white_g = rng.normal(0, noise.gyro_noise_density / np.sqrt(dt), (n, 3))
    return accel + bias_a + white_a, gyro + bias_g + white_g, (bias_a, bias_g)
