"""What a real SUPERball senses: rod IMUs, motor encoders, cable tensions and a position fix,
with noise and bias, and the observation a robot policy is given from them.

Each of SUPERball's six rods carries an IMU at its centre (MPU-9250 class: accelerometer,
gyroscope, magnetometer) and each actuated cable a motor encoder; tension sensors sit on the
cables. Nothing measures rod positions or velocities in the world. The signals (rod frame: z along
the rod, from end ``2i`` to end ``2i+1``) and the noise model, per reading (the IMUs at every
physics step, the rest once per control period) and per episode:

======================  =====================  ==============  ===============================
signal                  units                  white noise     bias (uniform, drawn per episode)
======================  =====================  ==============  ===============================
accelerometer (6 x 3)   m/s^2, specific force  0.05            +-0.1 per axis
                        (reads +9.81 up at
                        rest)
gyroscope (6 x 3)       rad/s                  0.005           +-0.02 per axis
magnetometer (6 x 3)    uT (Earth's field 50   0.5             +-2.0 per axis (hard-iron
                        uT, 60 deg dip, north                  residue after calibration)
                        = world +x)
encoders (m)            m, motor position =    0.001           none
                        rest length
tensions (24)           N (optional)           2.0             +-5.0
position fix (2)        m, the centroid from   0.10            none
                        ranging beacons
                        (horizontal)
======================  =====================  ==============  ===============================

The levels are datasheet-like orders of magnitude for a calibrated MEMS IMU sampled through a
low-pass filter, 12-bit motor encoders and strain-gauge tension sensors, not one part's figures;
:class:`SensorNoise` holds them (``scale`` multiplies all of them, which domain randomisation uses).

The IMUs are read at the physics rate (500 Hz at the default timestep; the observation holds the
period's last sample, taken 2 ms before its end), the encoders, tensions and position fix once
per control period.

The **robot observation** (``obs="robot"`` of :class:`~gpslab.envs.superball.SuperballEnv`)
is what an on-board estimator makes of these signals, in the *goal frame* (x towards the goal
bearing, z up): each rod's attitude from a complementary filter on its own IMU
(:class:`AttitudeFilter`: the gyroscope integrated at the IMU rate, pulled towards the
accelerometer's "up" and the magnetometer's "north", as Mahony et al.'s filter does), hence the
rod axis (6 x 3, unit vectors) and the rod's angular velocity (6 x 3, rad/s, the gyroscope
rotated into the goal frame), then the encoders (m) and, with ``tensions=True``, the tensions
(N / 100). The goal bearing is relative to the compass (bearing 0 = magnetic north = world +x),
so one network rolls towards any bearing. A single accelerometer + magnetometer reading (TRIAD,
:func:`triad_attitude`) is right at rest, but while the robot rolls the rods' centres accelerate
in every flop and its rod axes are off by a median 12 deg, 95 % within 95 deg; the filter's by a
median 3.4 deg, 95 % within 8.8 deg, at most 11.6 deg with the noise above (30 s of the
scripted gait: ``python -m gpslab.scripts.robot_sensors``), which is why the gyroscope carries
the attitude between corrections.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from gpslab.validation import check_positive

__all__ = ["AttitudeFilter", "SensorNoise", "SensorReadings", "SensorSuite", "triad_attitude",
           "robot_features", "robot_obs_dim"]

_G = 9.81


@dataclass(frozen=True)
class SensorNoise:
    """Noise levels of the robot's sensors (see the module docstring's table for units).

    ``*_std`` are white-noise standard deviations per reading; ``*_bias`` half-widths of a
    uniform bias drawn per episode and per axis; ``scale`` multiplies every level (0 gives
    noiseless sensors).
    """

    accel_std: float = 0.05
    accel_bias: float = 0.1
    gyro_std: float = 0.005
    gyro_bias: float = 0.02
    mag_std: float = 0.5
    mag_bias: float = 2.0
    encoder_std: float = 0.001
    tension_std: float = 2.0
    tension_bias: float = 5.0
    position_std: float = 0.10
    scale: float = 1.0

    def __post_init__(self):
        for f in dataclasses.fields(self):
            check_positive(f.name, getattr(self, f.name), allow_zero=True)

    @classmethod
    def from_value(cls, value) -> SensorNoise:
        """None (the defaults), a SensorNoise, or a mapping of its fields."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, Mapping):
            known = [f.name for f in dataclasses.fields(cls)]
            unknown = sorted(set(value) - set(known))
            if unknown:
                raise ValueError(f"sensor_noise has unknown key(s) {unknown}; known: {known}")
            return cls(**{k: float(v) for k, v in value.items()})
        raise TypeError(f"sensor_noise must be a SensorNoise or a mapping, got "
                        f"{type(value).__name__}")

    def scaled(self, factor: float) -> SensorNoise:
        """The same levels times ``factor`` (on top of ``scale``)."""
        return dataclasses.replace(self, scale=self.scale * check_positive("factor", factor,
                                                                           allow_zero=True))


@dataclass
class SensorReadings:
    """One reading of every sensor. Rod-frame IMU signals (6, 3); ``encoders`` (m,) m;
    ``tensions`` (24,) N; ``position`` (2,) m, the horizontal position fix; ``attitude``
    (6, 3, 3) the attitude filter's world-from-rod estimate (None: use :func:`triad_attitude`)."""

    accel: np.ndarray
    gyro: np.ndarray
    mag: np.ndarray
    encoders: np.ndarray
    tensions: np.ndarray
    position: np.ndarray
    attitude: np.ndarray | None = None


class SensorSuite:
    """The noisy sensors of one robot: biases drawn at :meth:`reset`, the IMUs read and
    filtered at every physics step (:meth:`imu_step`), the rest read at :meth:`read`.

    Parameters
    ----------
    noise : SensorNoise
    slices : dict of ``data.sensordata`` slices (``SuperballModel.sensor_slices``) with
        ``imu`` (accelerometers), ``gyro`` and ``magnetometer``.
    gain : float, 1/s, the attitude filter's pull towards accelerometer and magnetometer.
    """

    def __init__(self, noise: SensorNoise, slices: Mapping[str, slice], gain: float = 0.3):
        missing = [k for k in ("imu", "gyro", "magnetometer") if k not in slices]
        if missing:
            raise ValueError(f"the model has no {missing} sensors (params.imu=True adds them)")
        self.noise = noise
        self.slices = dict(slices)
        self.filter = AttitudeFilter(gain)
        self._bias = None

    def _imu(self, sensordata: np.ndarray, noise: np.ndarray):
        """Readings of one IMU sample; ``noise`` (3, 6, 3) standard normal draws."""
        n, s, b, sd = self.noise, self._scale, self._bias, sensordata
        return (sd[self.slices["imu"]].reshape(6, 3) + b["accel"] + s * n.accel_std * noise[0],
                sd[self.slices["gyro"]].reshape(6, 3) + b["gyro"] + s * n.gyro_std * noise[1],
                1e6 * sd[self.slices["magnetometer"]].reshape(6, 3) + b["mag"]
                + s * n.mag_std * noise[2])

    def draw_period(self, rng: np.random.Generator, samples: int) -> None:
        """Draw the IMU noise of the next ``samples`` readings at once (one call per control
        period instead of three per reading)."""
        self._noise, self._k = rng.standard_normal((samples, 3, 6, 3)), 0

    def reset(self, sensordata: np.ndarray, rng: np.random.Generator, scale: float = 1.0) -> None:
        """Draw this episode's biases (``scale`` multiplies the noise levels for the episode:
        domain randomisation's ``sensor_noise`` factor) and start the attitude filter from one
        reading of the robot at rest (``data.sensordata`` after ``mj_forward``)."""
        n, s = self.noise, self.noise.scale * float(scale)
        self._scale = s
        u = lambda half, shape: s * half * rng.uniform(-1.0, 1.0, size=shape)  # noqa: E731
        self._bias = {"accel": u(n.accel_bias, (6, 3)), "gyro": u(n.gyro_bias, (6, 3)),
                      "mag": u(n.mag_bias, (6, 3)), "tensions": u(n.tension_bias, 24)}
        self._accel, self._gyro, self._mag = self._imu(sensordata,
                                                       rng.standard_normal((3, 6, 3)))
        self.filter.reset(self._accel, self._mag)

    def imu_step(self, sensordata: np.ndarray, dt: float) -> None:
        """One IMU reading (the physics step's ``data.sensordata``) into the attitude filter,
        with the next noise sample of :meth:`draw_period`."""
        if self._bias is None:
            raise RuntimeError("SensorSuite.imu_step before reset")
        self._accel, self._gyro, self._mag = self._imu(sensordata, self._noise[self._k])
        self._k += 1
        self.filter.update_fast(self._accel, self._gyro, self._mag, dt)

    def read(self, encoders: np.ndarray, tensions: np.ndarray, centroid: np.ndarray,
             rng: np.random.Generator) -> SensorReadings:
        """The latest IMU readings with the motor positions (m,) m, cable tensions (24,) N and
        the position fix of the true centroid (3,) m, each with its noise."""
        if self._bias is None:
            raise RuntimeError("SensorSuite.read before reset")
        n, s, b = self.noise, self._scale, self._bias
        w = lambda std, shape: s * std * rng.standard_normal(shape)  # noqa: E731
        return SensorReadings(
            accel=self._accel.copy(), gyro=self._gyro.copy(), mag=self._mag.copy(),
            encoders=np.asarray(encoders, float) + w(n.encoder_std, np.shape(encoders)),
            tensions=np.asarray(tensions, float) + b["tensions"] + w(n.tension_std, 24),
            position=np.asarray(centroid, float)[:2] + w(n.position_std, 2),
            attitude=self.filter.R.copy())


class AttitudeFilter:
    """Complementary attitude filter for the six rod IMUs (Mahony-style, on rotation matrices).

    ``R`` (6, 3, 3) world-from-rod. Each update integrates the gyroscope plus a correction
    ``gain * (a_hat x up_est + m_hat x north_est)`` (rod frame) over ``dt``, where ``a_hat`` and
    ``m_hat`` are the measured up and horizontal north and ``*_est`` the filter's; the
    accelerometer's correction is dropped while its magnitude is more than ``gate`` (10 %) off
    gravity, and ``bias_gain`` integrates the correction into a gyroscope-bias estimate
    (Mahony's integral term). Gains in 1/s.
    """

    def __init__(self, gain: float = 0.3, bias_gain: float = 0.05, gate: float = 0.1):
        self.gain = check_positive("gain", gain, allow_zero=True)
        self.bias_gain = check_positive("bias_gain", bias_gain, allow_zero=True)
        self.gate = check_positive("gate", gate)
        self.R = None

    def reset(self, accel: np.ndarray, mag: np.ndarray) -> None:
        """Start from one reading (:func:`triad_attitude`), with no gyroscope bias."""
        self.R = np.ascontiguousarray(triad_attitude(accel, mag))
        self.bias = np.zeros((6, 3))

    def update(self, accel: np.ndarray, gyro: np.ndarray, mag: np.ndarray, dt: float) -> None:
        R = self.R
        up_est, north_est = R[:, 2, :], R[:, 0, :]           # world axes in the rod frame
        na = np.linalg.norm(accel, axis=-1, keepdims=True)
        a_hat = accel / np.maximum(na, 1e-9)
        trust = (np.abs(na - _G) < self.gate * _G).astype(float)
        m_h = mag - np.sum(mag * up_est, axis=-1, keepdims=True) * up_est
        m_hat = m_h / np.maximum(np.linalg.norm(m_h, axis=-1, keepdims=True), 1e-9)
        corr = trust * np.cross(a_hat, up_est) + np.cross(m_hat, north_est)
        self.bias -= self.bias_gain * corr * dt                # the gyroscope's bias estimate
        w = (gyro - self.bias + self.gain * corr) * dt         # rod-frame rotation this step
        self.R = _orthonormal(R @ _expm_so3(w))

    def update_fast(self, accel, gyro, mag, dt: float) -> None:
        """:meth:`update`, compiled (in place; tested equal to it)."""
        from gpslab.envs.superball._imu_kernel import attitude_step

        attitude_step(self.R, self.bias, accel, gyro, mag, float(dt), self.gain,
                      self.bias_gain, self.gate, _G)


def _expm_so3(w: np.ndarray) -> np.ndarray:
    """exp of the skew matrices of rotation vectors (..., 3) -> (..., 3, 3) (Rodrigues)."""
    th = np.linalg.norm(w, axis=-1)[..., None, None]
    K = np.zeros(w.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -w[..., 2], w[..., 1], -w[..., 0]
    K[..., 1, 0], K[..., 2, 0], K[..., 2, 1] = w[..., 2], -w[..., 1], w[..., 0]
    small = th < 1e-8
    a = np.where(small, 1.0, np.sin(th) / np.where(small, 1.0, th))
    b = np.where(small, 0.5, (1.0 - np.cos(th)) / np.where(small, 1.0, th * th))
    return np.eye(3) + a * K + b * (K @ K)


def _orthonormal(R: np.ndarray) -> np.ndarray:
    """Gram-Schmidt on the columns of (..., 3, 3): the first axis kept, the third their cross."""
    c0 = R[..., :, 0] / np.linalg.norm(R[..., :, 0], axis=-1, keepdims=True)
    c1 = R[..., :, 1] - np.sum(c0 * R[..., :, 1], axis=-1, keepdims=True) * c0
    c1 = c1 / np.linalg.norm(c1, axis=-1, keepdims=True)
    return np.stack([c0, c1, np.cross(c0, c1)], axis=-1)


def triad_attitude(accel: np.ndarray, mag: np.ndarray) -> np.ndarray:
    """Rod attitudes (..., 3, 3) world-from-rod (columns: the rod axes in the world frame; world
    x = magnetic north, z = up) from accelerometer and magnetometer readings (..., 3) in the rod
    frame. TRIAD: up = accel / |accel|, north = the field's part orthogonal to up."""
    up = accel / np.maximum(np.linalg.norm(accel, axis=-1, keepdims=True), 1e-9)
    north = mag - np.sum(mag * up, axis=-1, keepdims=True) * up
    north = north / np.maximum(np.linalg.norm(north, axis=-1, keepdims=True), 1e-9)
    west = np.cross(up, north)
    # rows: the world axes (north, west = +y, up) in the rod frame -> world-from-rod
    return np.stack([north, west, up], axis=-2)


def robot_obs_dim(n_motors: int, tensions: bool = False) -> int:
    """Size of the robot observation: 18 axes + 18 angular velocities + motors (+ 24)."""
    return 36 + int(n_motors) + (24 if tensions else 0)


def robot_features(readings: SensorReadings, goal_frame: np.ndarray,
                   tensions: bool = False) -> np.ndarray:
    """The robot observation (see the module docstring) from one reading and the goal frame
    (3, 3) world-to-goal rotation (x towards the goal bearing, z up)."""
    R = (readings.attitude if readings.attitude is not None     # (6, 3, 3) world-from-rod
         else triad_attitude(readings.accel, readings.mag))
    axes = R[:, :, 2] @ goal_frame.T                             # rod z axes, goal frame
    omega = np.einsum("rij,rj->ri", R, readings.gyro) @ goal_frame.T
    parts = [axes.ravel(), omega.ravel(), readings.encoders]
    if tensions:
        parts.append(readings.tensions / 100.0)
    return np.concatenate(parts)
