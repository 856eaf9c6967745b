"""Sensors of the simulated robot: RGB-D camera, planar IMU and wheel encoders, with noise models.

Every sensor draws its noise from its own `numpy.random.Generator`, handed in by the caller, so that
results are deterministic and one sensor's draws never shift another's. Frames follow REP-103: the
camera looks along the body x axis; IMU and wheel quantities are in the body frame.
"""

from __future__ import annotations

import math

import numpy as np

from sims.world.config import CameraConfig, DepthNoiseConfig, ImuConfig, RgbNoiseConfig, WheelConfig
from sims.world.types import CameraIntrinsics, ImuSamples, WheelReading


class RgbdCamera:
    """Renders (rgb, depth) at a body pose with pybullet's deterministic CPU TinyRenderer.

    depth is the z-depth along the optical axis in metres (float32), linearised from the z-buffer;
    values outside [near, far) read 0. rgb is (H, W, 3) uint8, row 0 at the top of the image.
    """

    def __init__(self, client, config: CameraConfig) -> None:
        import pybullet as p

        self._client = client
        self._renderer = p.ER_TINY_RENDERER
        self.config = config
        self._proj = client.computeProjectionMatrixFOV(config.vfov_deg, config.width / config.height,
                                                       config.near, config.far)
        self._light: dict = {}

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """Pinhole intrinsics of the rendered frames; integer pixel coordinates are pixel centres.
        TinyRenderer casts column j through image coordinate j, so its optical axis lies at
        (W / 2, H / 2 - 1), half a pixel right of and above the array's centre
        (`vo_model.refine.PrincipalPoint.TINY_RENDERER`)."""
        c = self.config
        f = c.focal
        return CameraIntrinsics(c.width, c.height, f, f, c.width / 2.0, c.height / 2.0 - 1.0,
                                c.mount_height, c.near, c.far)

    def set_light(self, direction: tuple[float, float, float]) -> None:
        """Directional light of the current scene (unit vector towards the light, map frame)."""
        self._light = dict(lightDirection=list(direction), lightColor=[1.0, 1.0, 1.0],
                           lightAmbientCoeff=0.55, lightDiffuseCoeff=0.45, lightSpecularCoeff=0.05)

    def render(self, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Noise-free (rgb, depth) seen from body pose (x, y, yaw)."""
        c = self.config
        x, y, yaw = (float(v) for v in pose)
        eye = [x, y, c.mount_height]
        target = [x + math.cos(yaw), y + math.sin(yaw), c.mount_height]
        view = self._client.computeViewMatrix(eye, target, [0.0, 0.0, 1.0])
        _, _, rgba, zbuf, _ = self._client.getCameraImage(
            c.width, c.height, view, self._proj, renderer=self._renderer, shadow=0,
            flags=self._no_segmentation(), **self._light)
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(c.height, c.width, 4)[..., :3]
        z = np.asarray(zbuf, dtype=np.float32).reshape(c.height, c.width)
        near, far = np.float32(c.near), np.float32(c.far)
        # OpenGL depth buffer value -> metric z-depth along the optical axis
        depth = far * near / (far - (far - near) * z)
        depth[(z >= 1.0) | (depth >= far) | (depth < near)] = 0.0
        return np.ascontiguousarray(rgb), depth.astype(np.float32, copy=False)

    @staticmethod
    def _no_segmentation() -> int:
        import pybullet as p

        return p.ER_NO_SEGMENTATION_MASK


class RgbNoise:
    """Gaussian pixel noise: clip(rgb/255 + std * N(0, 1), 0, 1), back to uint8."""

    def __init__(self, config: RgbNoiseConfig) -> None:
        self.config = config

    def apply(self, rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        if not self.config.enabled or self.config.std == 0.0:
            return rgb
        # working in uint8 units avoids two full-image scalings
        noise = rng.standard_normal(rgb.shape, dtype=np.float32)
        noise *= np.float32(255.0 * self.config.std)
        noise += rgb
        np.clip(noise, 0.0, 255.0, out=noise)
        return np.rint(noise).astype(np.uint8)


class DepthNoise:
    """Redwood-style depth noise: per-pixel sampling jitter, disparity noise and quantisation,
    no return at or beyond `max_range`. Invalid input pixels (0) stay 0."""

    def __init__(self, config: DepthNoiseConfig, near: float, far: float) -> None:
        self.config = config
        self.near, self.far = near, far
        self._grid: tuple[np.ndarray, np.ndarray] | None = None

    def apply(self, depth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        c = self.config
        if not c.enabled:
            return depth
        h, w = depth.shape
        if self._grid is None or self._grid[0].shape != (h, w):
            rows, cols = np.meshgrid(np.arange(h, dtype=np.float32), np.arange(w, dtype=np.float32),
                                     indexing="ij")
            self._grid = (rows, cols)
        noise = rng.standard_normal((3, h, w), dtype=np.float32)
        r = np.clip(np.rint(self._grid[0] + c.jitter_px * noise[0]), 0, h - 1).astype(np.intp)
        q = np.clip(np.rint(self._grid[1] + c.jitter_px * noise[1]), 0, w - 1).astype(np.intp)
        d = depth[r, q]
        valid = (d > 0.0) & (d < c.max_range)
        with np.errstate(divide="ignore", invalid="ignore"):
            disparity = c.disparity_baseline / d + c.disparity_std * noise[2]
            disparity = np.rint(disparity * c.disparity_quantum) / c.disparity_quantum
            out = (c.disparity_baseline / disparity).astype(np.float32)
        valid &= (disparity > 0.0) & (out >= self.near) & (out < self.far)
        out[~valid] = 0.0
        return out


class Imu:
    """Planar IMU sampled through an action at `rate_hz`.

    Sample k of a step stands for the interval [t0 + k dt, t0 + (k+1) dt] and is stamped at its end.
    gyro_z is the mean true yaw rate over the interval (so the noise-free samples integrate exactly
    to the true heading change) + bias + white noise; the bias random-walks through the episode.
    accel_xy is what a MEMS accelerometer on a wheeled base reads (`ImuConfig` has the model and
    its sources): the true acceleration of the body in the body frame (finite differences of the
    sub-step motion; the robot is at rest before and after each action) with a scale error,
    gravity leaking in through the base's pitch and roll and the floor's tilt, a random-walking
    bias, wheel vibration and white noise.

    Random draws: the gyro and the accelerometer's turn-on bias and white noise come from the IMU
    stream in the same order as before the accelerometer model grew, and everything added since
    (scale, tilt, bias walk, vibration) from a child stream spawned from it, so that every other
    reading of an episode is bit-identical to the simpler model's.
    """

    def __init__(self, config: ImuConfig) -> None:
        self.config = config
        self.gyro_bias = 0.0
        self.accel_bias = np.zeros(2)
        self.accel_scale = np.zeros(2)
        self.floor_tilt = np.zeros(2)
        self._accel_rng: np.random.Generator | None = None

    def reset(self, rng: np.random.Generator) -> None:
        """Draw this episode's biases, scale error and floor tilt."""
        c = self.config
        if c.noise_enabled:
            self.gyro_bias = float(c.gyro_bias_init_std * rng.standard_normal())
            self.accel_bias = c.accel_bias_init_std * rng.standard_normal(2)
            # spawn() derives a child seed sequence and draws nothing from `rng`.
            self._accel_rng = rng.spawn(1)[0]
            self.accel_scale = c.accel_scale_std * self._accel_rng.standard_normal(2)
            self.floor_tilt = c.floor_tilt_std * self._accel_rng.standard_normal(2)
        else:
            self.gyro_bias, self.accel_bias = 0.0, np.zeros(2)
            self.accel_scale, self.floor_tilt, self._accel_rng = np.zeros(2), np.zeros(2), None

    def sample(self, t0: float, dt: float, poses: np.ndarray, rng: np.random.Generator) -> ImuSamples:
        """Samples of one step from the true poses (N+1, 3) at t0, t0 + dt, ..., t0 + N dt."""
        c = self.config
        n = len(poses) - 1
        t = t0 + dt * np.arange(1, n + 1)
        dyaw = np.mod(np.diff(poses[:, 2]) + np.pi, 2.0 * np.pi) - np.pi
        gyro = dyaw / dt
        vel = np.diff(poses[:, :2], axis=0) / dt  # mean world velocity over each interval
        acc_world = np.diff(np.vstack([vel, np.zeros((1, 2))]), axis=0) / dt
        yaw = poses[1:, 2]
        cy, sy = np.cos(yaw), np.sin(yaw)
        acc = np.stack([cy * acc_world[:, 0] + sy * acc_world[:, 1],
                        -sy * acc_world[:, 0] + cy * acc_world[:, 1]], axis=1)
        if c.noise_enabled:
            z = rng.standard_normal((n, 4))
            walk = self.gyro_bias + np.cumsum(c.gyro_bias_walk * math.sqrt(dt) * z[:, 0])
            self.gyro_bias = float(walk[-1])
            gyro = gyro + walk + c.gyro_noise_density / math.sqrt(dt) * z[:, 1]
            acc = self._mems(acc, vel, dyaw / dt, yaw, dt) + c.accel_noise_density / math.sqrt(dt) * z[:, 2:]
        return ImuSamples(t=t, gyro_z=gyro, accel_xy=acc)

    def _mems(self, acc: np.ndarray, vel: np.ndarray, rate: np.ndarray, yaw: np.ndarray, dt: float) -> np.ndarray:
        """The accelerometer's systematic errors and vibration on the true body accelerations
        (n, 2), given the mean world velocities (n, 2), yaw rates (n,) and yaws (n,) of the samples."""
        c = self.config
        extra = self._accel_rng.standard_normal((len(acc), 4))
        g = c.gravity
        # The base pitches back (nose up) as it speeds up, so the x axis sees +g sin(pitch); the
        # same for roll and y.
        out = acc + g * np.sin(c.pitch_per_accel * acc)
        out *= 1.0 + self.accel_scale
        # The floor's slope is fixed in the world: the body sees it rotate with the heading.
        cy, sy = np.cos(yaw), np.sin(yaw)
        out[:, 0] += g * (cy * self.floor_tilt[0] + sy * self.floor_tilt[1])
        out[:, 1] += g * (-sy * self.floor_tilt[0] + cy * self.floor_tilt[1])
        walk = self.accel_bias + np.cumsum(c.accel_bias_walk * math.sqrt(dt) * extra[:, 0:2], axis=0)
        self.accel_bias = walk[-1].copy()
        out += walk
        forward = np.abs(cy * vel[:, 0] + sy * vel[:, 1])
        wheel_speed = forward + np.abs(rate) * c.wheel_half_track
        level = c.vibration_rms * np.minimum(1.0, wheel_speed / c.vibration_ref_speed)
        out += level[:, None] * extra[:, 2:4]
        return out


class WheelEncoders:
    """Wheel odometry of one step from the motion the wheels rolled.

    The wheels roll the planned motion (the commanded action with its actuation noise) even when
    the body is blocked. Reported distance = scale_d * (d * (1 + slip_bias) + slip_std * |d| * N),
    dyaw = scale_yaw * (dyaw + slip_std * |dyaw| * N + yaw_slip_per_metre * |d| * N), with
    d = +-|(dx, dy)| signed by dx and per-episode calibration scales drawn at `reset`.
    """

    def __init__(self, config: WheelConfig) -> None:
        self.config = config
        self.scale = np.ones(2)

    def reset(self, rng: np.random.Generator) -> None:
        """Draw this episode's calibration error (distance scale, heading scale)."""
        c = self.config
        self.scale = 1.0 + c.calibration_std * rng.standard_normal(2) if c.noise_enabled else np.ones(2)

    def read(self, t0: float, t1: float, rolled: np.ndarray, rng: np.random.Generator) -> WheelReading:
        """The reading for a step whose wheels rolled the body-frame increment `rolled` (3,)."""
        c = self.config
        d = math.copysign(math.hypot(rolled[0], rolled[1]), rolled[0])
        dyaw = float(rolled[2])
        if c.noise_enabled:
            z = rng.standard_normal(3)
            d_meas = self.scale[0] * (d * (1.0 + c.slip_bias) + c.slip_std * abs(d) * z[0])
            dyaw_meas = self.scale[1] * (dyaw + c.slip_std * abs(dyaw) * z[1]
                                         + c.yaw_slip_per_metre * abs(d) * z[2])
            d, dyaw = float(d_meas), float(dyaw_meas)
        return WheelReading(t0=t0, t1=t1, distance=d, dyaw=dyaw)
