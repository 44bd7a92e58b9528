"""Optional depth-sensor noise for the simulated camera: a Kinect-like structured-light model.

The rendered depth is exact; `apply_depth_noise` turns it into what a Kinect v1 would return,
so that users can test how robust the pipeline is. The model ("kinect"):

- Axial noise, Nguyen, Izadi and Lovell, "Modeling Kinect Sensor Noise for Improved 3D
  Reconstruction and Tracking", 3DIMPVT 2012, eq. for sigma_z: a Gaussian along the ray with
  sigma_z(z, theta) = 0.0012 + 0.0019 (z - 0.4)^2 [m] for theta <= 60 deg, plus
  0.0001 / sqrt(z) * theta^2 / (pi/2 - theta)^2 [m] beyond, where z is the depth [m] and
  theta the angle between the surface normal and the viewing ray.
- Lateral noise, same paper: sigma_L = 0.8 + 0.035 theta / (pi/2 - theta) [px] of the
  Kinect's 585 px focal length, i.e. sigma_L z / 585 [m], rescaled to this camera's pixels;
  each pixel reads the depth of a neighbour displaced by that Gaussian (rounded to a pixel).
- No return (depth 0, what `Observation.depth_m` calls invalid and perception ignores):
  outside the working range (0.5-5 m, Khoshelham and Oude Elberink, "Accuracy and
  Resolution of Kinect Depth Data for Indoor Mapping Applications", Sensors 2012); in the
  projector's shadow beside every depth edge (the projector sits `baseline_m` = 7.5 cm to
  the camera's right, same source: a pixel is dark when a nearer surface to its right
  blocks the projector's ray, i.e. its disparity f b / z is exceeded by a pixel s columns
  to the right by at least s); at grazing angles beyond `grazing_max_deg` (torc's choice:
  Nguyen et al.'s measurements end near 80 deg, where sigma_z has grown tenfold); and at
  random pixels with probability `random_dropout` (torc's choice).

Every random draw comes from the generator the caller passes (`SimService` seeds one per
observation from the episode seed), so a frame is reproducible. Vectorised NumPy: a 640x480
frame costs less than rendering it (tens of ms on one core).
The segmentation image is not touched: it stays the ground truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from protocol.errors import ConfigError

DEPTH_NOISE_MODELS = ("none", "kinect")
DEPTH_NOISE_STREAM = 0x6A09E667  # seed-sequence key of the noise draws (see SimService.observe)


@dataclass(frozen=True)
class DepthNoiseConfig:
    """Depth noise model and its parameters (defaults: the papers cited in the module).

    Attributes:
        model: "none" (the rendered depth, exact) or "kinect".
        axial_base_m: sigma_z at z = `axial_z0_m` [m] (Nguyen et al. 2012).
        axial_quadratic_m: growth of sigma_z with (z - z0)^2 [1/m] (Nguyen et al. 2012).
        axial_z0_m: depth of the smallest sigma_z [m] (Nguyen et al. 2012).
        axial_angle_m: the angle term's coefficient [m^1.5] (Nguyen et al. 2012).
        axial_angle_from_deg: the angle term applies beyond this angle [deg] (Nguyen et al.).
        lateral_base_px: sigma_L at normal incidence [Kinect px] (Nguyen et al. 2012).
        lateral_angle_px: the angle term of sigma_L [Kinect px] (Nguyen et al. 2012).
        model_focal_px: focal length of the pixels sigma_L is given in [px] (Nguyen et al.).
        baseline_m: camera-projector distance, projector to the camera's right [m]
            (Khoshelham and Oude Elberink 2012); 0 casts no shadows.
        range_m: depths with a return (min, max) [m] (Khoshelham and Oude Elberink 2012).
        grazing_max_deg: beyond this angle between normal and ray no return [deg] (torc).
        random_dropout: probability that any pixel has no return [-] (torc).
    """

    model: str = "none"
    axial_base_m: float = 0.0012
    axial_quadratic_m: float = 0.0019
    axial_z0_m: float = 0.4
    axial_angle_m: float = 0.0001
    axial_angle_from_deg: float = 60.0
    lateral_base_px: float = 0.8
    lateral_angle_px: float = 0.035
    model_focal_px: float = 585.0
    baseline_m: float = 0.075
    range_m: tuple[float, float] = (0.5, 5.0)
    grazing_max_deg: float = 80.0
    random_dropout: float = 0.002

    def __post_init__(self) -> None:
        if self.model not in DEPTH_NOISE_MODELS:
            raise ConfigError(
                f"unknown depth noise model {self.model!r}; valid: {', '.join(DEPTH_NOISE_MODELS)}",
                valid=list(DEPTH_NOISE_MODELS),
            )
        numbers = ("axial_base_m", "axial_quadratic_m", "axial_angle_m", "lateral_base_px")
        for name in (*numbers, "lateral_angle_px", "baseline_m"):
            value = getattr(self, name)
            if not value >= 0.0:
                raise ConfigError(f"DepthNoiseConfig.{name} must be >= 0, got {value}")
        if not 0.0 < self.range_m[0] < self.range_m[1] or self.model_focal_px <= 0:
            raise ConfigError("DepthNoiseConfig: need 0 < range_m[0] < range_m[1], focal > 0")
        if not 0.0 < self.grazing_max_deg < 90.0 or not 0.0 <= self.random_dropout < 1.0:
            raise ConfigError(
                "DepthNoiseConfig: grazing_max_deg must be in (0, 90), random_dropout in [0, 1)",
                got=(self.grazing_max_deg, self.random_dropout),
            )

    @property
    def enabled(self) -> bool:
        """False: observations carry the rendered depth unchanged."""
        return self.model != "none"

    def axial_sigma_m(self, z_m: np.ndarray, theta_rad: np.ndarray) -> np.ndarray:
        """Nguyen et al.'s sigma_z [m] at depth `z_m` [m] and incidence `theta_rad` [rad]."""
        z = np.asarray(z_m, np.float32)
        theta = np.asarray(theta_rad, np.float32)
        sigma = self.axial_base_m + self.axial_quadratic_m * (z - self.axial_z0_m) ** 2
        ratio = theta / np.maximum(np.float32(0.5 * math.pi) - theta, np.float32(1e-3))
        angled = theta > math.radians(self.axial_angle_from_deg)
        extra = self.axial_angle_m / np.sqrt(np.maximum(z, 1e-3)) * ratio**2
        return np.where(angled, sigma + extra, sigma).astype(np.float32)

    def lateral_sigma_px(self, theta_rad: np.ndarray, focal_px: float) -> np.ndarray:
        """Nguyen et al.'s sigma_L in this camera's pixels (focal length `focal_px`)."""
        theta = np.asarray(theta_rad, np.float32)
        ratio = theta / np.maximum(np.float32(0.5 * math.pi) - theta, np.float32(1e-3))
        sigma = self.lateral_base_px + self.lateral_angle_px * ratio
        return (sigma * (focal_px / self.model_focal_px)).astype(np.float32)


def incidence_rad(depth_m: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Angle between each pixel's surface normal and its viewing ray [rad], (H, W).

    Normals from central differences of the back-projected points; pixels at the image
    border or beside a depth of 0 get pi/2, pixels across a depth edge come out near it.
    """
    z = np.asarray(depth_m, np.float32)
    h, w = z.shape
    x = (np.arange(w, dtype=np.float32)[None, :] - np.float32(K[0, 2])) / np.float32(K[0, 0])
    y = (np.arange(h, dtype=np.float32)[:, None] - np.float32(K[1, 2])) / np.float32(K[1, 1])
    px, py = x * z, y * z
    # differences along u (a) and v (b) of the points (x z, y z, z) at interior pixels
    ax, ay, az = (c[1:-1, 2:] - c[1:-1, :-2] for c in (px, py, z))
    bx, by, bz = (c[2:, 1:-1] - c[:-2, 1:-1] for c in (px, py, z))
    nx, ny, nz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
    rx, ry = np.broadcast_to(x[:, 1:-1], nx.shape), np.broadcast_to(y[1:-1, :], nx.shape)
    num = np.abs(nx * rx + ny * ry + nz)
    den = np.sqrt((nx * nx + ny * ny + nz * nz) * (rx * rx + ry * ry + 1.0))
    cos = np.zeros((h, w), np.float32)
    np.divide(num, den, out=cos[1:-1, 1:-1], where=den > 0)
    return np.arccos(np.minimum(cos, 1.0))


def projector_shadow(depth_m: np.ndarray, focal_px: float, baseline_m: float) -> np.ndarray:
    """Pixels the projector (`baseline_m` to the camera's right) cannot light, (H, W) bool.

    With disparity d = f b / z, the projector's ray to pixel u passes behind the surface
    at a pixel u' > u of the same row when d(u') - d(u) >= u' - u; a running maximum of
    d(u') - u' from the right finds that in one pass. Surfaces at depth 0 or non-finite
    depth cast no shadow.
    """
    z = np.asarray(depth_m, np.float32)
    h, w = z.shape
    if baseline_m <= 0.0:
        return np.zeros((h, w), bool)
    real = np.isfinite(z) & (z > 0)
    d = np.where(real, np.float32(focal_px * baseline_m) / np.where(real, z, 1.0), 0.0)
    g = d - np.arange(w, dtype=np.float32)[None, :]
    ahead = np.full((h, w), -np.inf, np.float32)  # max of g over the pixels right of u
    ahead[:, :-1] = np.maximum.accumulate(g[:, :0:-1], axis=1)[:, ::-1]
    return real & (ahead >= g)


def apply_depth_noise(
    depth_m: np.ndarray, K: np.ndarray, rng: np.random.Generator, config: DepthNoiseConfig
) -> np.ndarray:
    """The depth a Kinect-like sensor returns for the exact `depth_m`; 0 = no return.

    Args:
        depth_m: rendered depth along the optical axis [m], (H, W).
        K: pinhole intrinsics [px], (3, 3).
        rng: the generator of every random draw (seed it per frame for reproducibility).
        config: the model; "none" returns `depth_m` itself, untouched.

    Returns:
        float32 (H, W) depth [m], a new array unless the model is "none".
    """
    if not config.enabled:
        return depth_m
    z = np.asarray(depth_m, np.float32)
    h, w = z.shape
    focal = float(K[0, 0])
    valid = np.isfinite(z) & (z >= config.range_m[0]) & (z <= config.range_m[1])
    z = np.where(valid, z, np.float32(0.0))
    theta = incidence_rad(z, K)
    dark = ~valid | (theta > math.radians(config.grazing_max_deg))
    dark |= projector_shadow(np.where(np.isfinite(depth_m), depth_m, 0.0), focal, config.baseline_m)
    theta = np.minimum(theta, np.float32(math.radians(config.grazing_max_deg)))
    # lateral noise: each pixel reads a neighbour displaced by N(0, sigma_L), to the pixel
    shift = rng.standard_normal((2, h, w), dtype=np.float32) * config.lateral_sigma_px(theta, focal)
    rows, cols = np.arange(h, dtype=np.float32)[:, None], np.arange(w, dtype=np.float32)[None, :]
    v = np.clip(np.rint(rows + shift[1]), 0, h - 1).astype(np.intp)
    u = np.clip(np.rint(cols + shift[0]), 0, w - 1).astype(np.intp)
    source = v * w + u
    z, theta, dark = (a.ravel().take(source) for a in (z, theta, dark))
    z = z + config.axial_sigma_m(z, theta) * rng.standard_normal((h, w), dtype=np.float32)
    dark |= rng.random((h, w), dtype=np.float32) < config.random_dropout
    return np.where(dark, np.float32(0.0), z).astype(np.float32)
