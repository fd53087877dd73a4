"""Sensor noise models and the F/T reading filter.

Pure functions and small stateful models driven by an explicit numpy
Generator, so the same seed gives the same noise. The simulator side
(``tasks/``) renders ideal images / reads ideal wrenches and passes them here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np
from filterpy.kalman import KalmanFilter


@dataclass(frozen=True)
class DepthNoiseModel:
    """RealSense D435-like active-stereo depth.

    Axial noise from disparity noise: sigma_z = z^2 * sigma_d / (f_d * b)
    (the standard stereo error model, D435 data sheet RMS-error formula),
    quantisation to ``depth_unit``, invalid pixels (0) where the stereo pair
    sees a depth discontinuity (edges, the inside of openings), plus random
    dropout.
    """

    baseline: float = 0.050
    """Stereo baseline (m); D435: 50 mm."""
    focal_px: float = 383.0
    """Depth imager focal length at 640 px width (px)."""
    sigma_disparity_px: float = 0.08
    """Subpixel disparity noise (px); 0.08 is the data sheet's typical value."""
    depth_unit: float = 0.001
    """Quantisation step of the z16 stream (m); D435 default 1 mm."""
    edge_jump: float = 0.003
    """Depth step (m) within ``edge_window`` px that invalidates a pixel."""
    edge_window: int = 11
    """Stereo matching window (px): a depth step inside it invalidates the pixel,
    which blanks small openings (a 4.5 mm HDMI mouth at 0.3 m is ~9 px)."""
    dropout: float = 0.003
    """Fraction of pixels randomly invalid."""
    z_min: float = 0.1
    """Closer than this the D435 returns no depth (m)."""

    def sigma(self, z: np.ndarray, scale: float = 1.0) -> np.ndarray:
        return scale * z**2 * self.sigma_disparity_px / (self.focal_px * self.baseline)

    def apply(self, z: np.ndarray, rng: np.random.Generator, scale: float = 1.0) -> np.ndarray:
        """Noisy depth (m, float32; 0 = invalid) from ideal depth ``z`` (m)."""
        z = np.asarray(z, dtype=np.float32)
        valid = z > self.z_min
        k = np.ones((self.edge_window, self.edge_window), np.uint8)
        zmax = cv2.dilate(np.where(valid, z, 0).astype(np.float32), k)
        zmin = cv2.erode(np.where(valid, z, 1e3).astype(np.float32), k)
        valid &= (zmax - zmin) < self.edge_jump
        valid &= rng.random(z.shape) >= self.dropout * max(scale, 0.0)
        noisy = z + rng.standard_normal(z.shape).astype(np.float32) * self.sigma(z, scale).astype(np.float32)
        noisy = np.round(noisy / self.depth_unit) * self.depth_unit
        return np.where(valid, noisy, 0.0).astype(np.float32)


@dataclass(frozen=True)
class ImageNoiseModel:
    """Shot + read noise on an 8-bit image: sigma^2 = read^2 + gain * I."""

    read_sigma: float = 1.5
    """Read noise (grey levels)."""
    shot_gain: float = 0.02
    """Shot-noise gain (grey levels per grey level)."""

    def apply(self, img: np.ndarray, rng: np.random.Generator, scale: float = 1.0) -> np.ndarray:
        f = img.astype(np.float32)
        sigma = scale * np.sqrt(self.read_sigma**2 + self.shot_gain * f)
        return np.clip(np.round(f + sigma * rng.standard_normal(img.shape)), 0, 255).astype(np.uint8)


def to_mono(rgb: np.ndarray) -> np.ndarray:
    """Monochrome CCD image from an RGB render (ITU-R 601 luma, OpenCV)."""
    return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)


FT_RANGE = np.array([290.0, 290.0, 580.0, 10.0, 10.0, 10.0])
"""Sensing range of the wrist F/T sensor (ATI Mini45 data sheet: N, N m); a
reading at it is saturated."""


@dataclass
class FTSensorModel:
    """A small 6-axis F/T sensor (ATI Mini45-like): constant bias, slow
    random-walk drift, white noise and quantisation to the resolution.

    Readings are the wrench the tool exerts on the sensor, ``[f; tau]`` in the
    sensor frame F at its origin (N, N m).
    """

    rng: np.random.Generator
    bias: np.ndarray = field(default_factory=lambda: np.zeros(6))
    noise_sigma: np.ndarray = field(default_factory=lambda: np.array([0.06, 0.06, 0.08, 0.0015, 0.0015, 0.0012]))
    drift_sigma: np.ndarray = field(default_factory=lambda: np.array([0.01, 0.01, 0.015, 2e-4, 2e-4, 2e-4]))
    """Random-walk drift, per sqrt(second)."""
    resolution: np.ndarray = field(default_factory=lambda: np.array([1 / 16, 1 / 16, 1 / 16, 1 / 752, 1 / 752, 1 / 752]))
    scale: float = 1.0
    drift: np.ndarray = field(default_factory=lambda: np.zeros(6))

    @staticmethod
    def with_random_bias(rng: np.random.Generator, scale: float = 1.0) -> FTSensorModel:
        bias = scale * rng.normal(0, [1.5, 1.5, 2.5, 0.05, 0.05, 0.03])
        return FTSensorModel(rng=rng, bias=bias, scale=scale)

    def measure(self, wrench: np.ndarray, dt: float) -> np.ndarray:
        """One reading of the true wrench after ``dt`` seconds since the last."""
        return self.measure_batch(np.asarray(wrench, float)[None], dt)[0]

    def measure_batch(self, wrenches: np.ndarray, dt: float) -> np.ndarray:
        """Readings (n, 6) of n true wrenches taken ``dt`` apart, the first
        ``dt`` after the last reading: the model of :meth:`measure` drawn for
        the batch at once (the drift's steps, then the white noise)."""
        n = len(wrenches)
        steps = self.scale * self.drift_sigma * math.sqrt(max(dt, 0.0)) * self.rng.standard_normal((n, 6))
        drift = self.drift + np.cumsum(steps, axis=0)
        self.drift = drift[-1].copy()
        w = wrenches + self.bias + drift + self.scale * self.noise_sigma * self.rng.standard_normal((n, 6))
        return np.clip(np.round(w / self.resolution) * self.resolution, -FT_RANGE, FT_RANGE)


def make_ft_filter(dt: float, process_sigma: float = 50.0, meas_sigma: float = 0.1) -> KalmanFilter:
    """A 6-D random-walk Kalman filter for F/T readings (filterpy).

    ``process_sigma`` (units/s^0.5) sets how fast the filtered wrench may move;
    ``meas_sigma`` is the reading noise. At 500 Hz the defaults behave like a
    ~10 ms low-pass, which cuts solver chatter (docs/cell.md) without lagging
    contact onsets.
    """
    kf = KalmanFilter(dim_x=6, dim_z=6)
    kf.F = np.eye(6)
    kf.H = np.eye(6)
    kf.Q = np.eye(6) * (process_sigma**2) * dt
    kf.R = np.eye(6) * meas_sigma**2
    kf.P = np.eye(6) * 1e3
    kf.x = np.zeros((6, 1))
    return kf


def filter_step(kf: KalmanFilter, z: np.ndarray) -> np.ndarray:
    kf.predict()
    kf.update(np.asarray(z, float).reshape(6, 1))
    return kf.x[:, 0].copy()


class TaredWrench:
    """A wrist wrench as an observation gives it, period by period: each
    control period's raw readings through the Kalman filter
    (:func:`make_ft_filter`), tared on the filtered mean of the first period
    read (``tare_first``; else zero until :meth:`tare`). ``ft`` is the last
    filtered reading minus the tare, zero before any period; ``period_raw``
    and ``period_filtered`` the last period's samples (n, 6)."""

    def __init__(self, dt: float, process_sigma: float = 50.0, meas_sigma: float = 0.1, tare_first: bool = True):
        self._filter = make_ft_filter(dt, process_sigma, meas_sigma)
        self._tare: np.ndarray | None = None if tare_first else np.zeros(6)
        self.ft = np.zeros(6)
        self.period_raw = np.zeros((0, 6))
        self.period_filtered = np.zeros((0, 6))

    def read(self, period_raw) -> None:
        """One control period's raw readings (n, 6), n >= 1."""
        self.period_raw = np.array(period_raw, float)
        self.period_filtered = np.array([filter_step(self._filter, z) for z in self.period_raw])
        if self._tare is None:
            self._tare = self.period_filtered.mean(axis=0)
        self.ft = self.period_filtered[-1] - self._tare

    def tare(self) -> None:
        """Tare on the last period's filtered mean (held still in free space)."""
        self._tare = self.period_filtered.mean(axis=0)
        self.ft = self.period_filtered[-1] - self._tare

    @property
    def tare_wrench(self) -> np.ndarray:
        """The wrench subtracted from the filtered readings (6)."""
        return np.zeros(6) if self._tare is None else self._tare.copy()
