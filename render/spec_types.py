"""The typed settings a dataset spec parses to: render, response, scene, targets, views.

render/spec.py reads and checks a TOML spec into these frozen dataclasses; the renderer, the
poses, the trajectory and the validators read them. Poses are 4x4 rigid transforms in metres,
angles are degrees, times seconds (a trajectory's stamps integer nanoseconds).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from omnisynth.render.cameras import CameraModelBase
from omnisynth.render.lens import Lens
from omnisynth.render.targets import Target


@dataclass(frozen=True)
class RenderSettings:
    spp: int = 32
    variant: str = "llvm_ad_rgb"
    max_depth: int = 4


@dataclass(frozen=True)
class NoiseModel:
    """Poisson-Gaussian sensor noise: electrons = Poisson(full_well * L) + N(0, read_noise).

    ``full_well``: the electrons a pixel holds (the signal's 1.0, where it clips);
    ``read_noise``: electrons rms (render/response.py)."""

    full_well: float
    read_noise: float


BAYER_PATTERNS = ("RGGB", "BGGR", "GRBG", "GBRG")
"""Colour filter mosaics, named by the filters of the top-left 2x2 cell read row by row."""
BAYER_OUTPUTS = ("raw", "bilinear", "ea", "vng")
"""What the PNG of a Bayer sensor holds: the 8-bit mosaic itself (a mono PNG) or RGB
demosaiced by OpenCV (bilinear, edge-aware, variable number of gradients)."""
AUTO_EXPOSURE_STATISTICS = ("mean", "percentile")


@dataclass(frozen=True)
class Bayer:
    """A colour filter mosaic: each pixel keeps the channel its filter passes."""

    pattern: str = "RGGB"
    output: str = "raw"


@dataclass(frozen=True)
class FixedPattern:
    """Fixed-pattern noise, the same for every frame of a dataset (seeded by the spec seed):
    PRNU, each pixel's gain 1 + prnu z (relative); DSNU, its dark offset dsnu z electrons."""

    prnu: float = 0.0
    dsnu: float = 0.0


@dataclass(frozen=True)
class AutoExposure:
    """Each frame's exposure chosen so that the board's pixels have ``statistic`` (their
    luminance's mean, or its ``percentile``-th percentile) equal to ``target`` (the linear
    signal, 1.0 = white) before noise."""

    statistic: str = "mean"
    target: float = 0.18
    percentile: float = 50.0


@dataclass(frozen=True)
class Response:
    """Camera response applied to the linear radiance L when the PNG is made.

    value = curve(clip(exposure * L [+ noise], 0, 1)), quantised to 8 bits. The sensor's
    effects (a Bayer mosaic, fixed-pattern noise, exposure time, gain, auto-exposure, a
    measured curve) are :class:`SensorResponse`'s fields; here they are class constants, all
    off, so a response without them has the fields (and dataset.json record) it always had.
    """

    exposure: float = 1.0
    curve: str = "srgb"
    gamma: float = 2.2
    noise: NoiseModel | None = None
    exposure_s: ClassVar[float | None] = None
    sensitivity: ClassVar[float | None] = None
    gain: ClassVar[float | None] = None
    curve_points: ClassVar[tuple[tuple[float, float], ...] | None] = None
    bayer: ClassVar[Bayer | None] = None
    fixed_pattern: ClassVar[FixedPattern | None] = None
    auto_exposure: ClassVar[AutoExposure | None] = None


@dataclass(frozen=True)
class SensorResponse(Response):
    """A response with the sensor's effects (render/response.py gives each formula):

    ``exposure_s`` (s) and ``sensitivity`` (electrons per unit radiance per second) replace
    ``exposure`` by exposure_s sensitivity / full_well; ``gain``: electrons per 8-bit digital
    number (white = 255 gain electrons; None: white = the full well); ``curve_points``: the
    measured curve's (linear, value) points when ``curve`` is "measured"; ``bayer``,
    ``fixed_pattern``, ``auto_exposure``: None when off."""

    exposure_s: float | None = None
    sensitivity: float | None = None
    gain: float | None = None
    curve_points: tuple[tuple[float, float], ...] | None = None
    bayer: Bayer | None = None
    fixed_pattern: FixedPattern | None = None
    auto_exposure: AutoExposure | None = None


@dataclass(frozen=True)
class Light:
    type: str  # "sphere"
    position: tuple[float, float, float]
    radius: float
    radiance: float


@dataclass(frozen=True)
class Room:
    """An axis-aligned box seen from inside, walls textured with seeded procedural patterns."""

    size: tuple[float, float, float]
    center: tuple[float, float, float]
    texture_seed: int
    style: str = "box"  # "box": six textured walls; "furnished": render/furniture.py


@dataclass(frozen=True)
class SceneSettings:
    environment: float = 0.5
    room: Room | None = None
    lights: tuple[Light, ...] = ()
    mitsuba: str | None = None  # a Mitsuba 3 scene file, as the spec names it


@dataclass(frozen=True)
class PlacedTarget:
    board: Target
    T_world_target: np.ndarray = field(repr=False)
    deformation: Any = None  # render/targets/deformation.py: Deformation, None: the ideal board


@dataclass(frozen=True)
class AroundTargetViews:
    """Random camera poses looking at a target, seeded; every corner must be visible."""

    target: str
    count: int
    distance: tuple[float, float]
    off_axis_deg: tuple[float, float]
    tilt_deg: tuple[float, float]
    margin_px: float
    max_attempts: int


@dataclass(frozen=True)
class LookAt:
    origin: np.ndarray
    target: np.ndarray
    up: np.ndarray


@dataclass(frozen=True)
class ListedViews:
    frames: tuple[LookAt, ...]


@dataclass(frozen=True)
class Motion:
    """A camera displacement expressed in the first camera's frame (OpenCV axes).

    The second camera's centre is at ``distance * direction`` and its axes are the first
    camera's rotated by ``rotation_deg`` about ``rotation_axis``: T_cam1_cam2 = [R | t].
    """

    name: str
    direction: np.ndarray
    distance: float
    rotation_axis: np.ndarray
    rotation_deg: float


@dataclass(frozen=True)
class MotionViews:
    """Frame 0 at ``base``; frame k the base camera moved by motion k (pairs (0, k))."""

    base: LookAt
    motions: tuple[Motion, ...]


@dataclass(frozen=True)
class Waypoint:
    """A look-at pose at ``time`` seconds."""

    time: float
    view: LookAt


@dataclass(frozen=True)
class TrajectoryViews:
    """A sequence: frame k at ``timestamps_ns[k]`` with pose ``poses[k]`` (T_world_cam), from
    a TUM file or from waypoints (the file's text and the spec's fields stay in the spec)."""

    timestamps_ns: tuple[int, ...]
    poses: tuple[np.ndarray, ...] = field(repr=False)
    interpolation: str = "catmull-rom"
    """``views.interpolation``: "catmull-rom" (render/trajectory.py's C1 curve through the
    waypoints, or a TUM file's own poses) or "bspline" (render/spline.py's C2 spline)."""
    spline: Any = field(default=None, repr=False, compare=False)
    """The render.spline.PoseSpline (T_world_rig) the poses come from with "bspline"; None
    with "catmull-rom" (typed Any: render.spline imports this module)."""


IMU_DEFAULT_GRAVITY = (0.0, 9.80665, 0.0)
"""g in omnisynth's worlds, m/s^2: their y axis points down (scenes/room_sequence.toml: the
ceiling at y = -1.5, the floor at y = +1.5), so gravity is +9.80665 along y."""


@dataclass(frozen=True)
class ImuSettings:
    """The spec's ``[imu]`` table (render/spec_imu.py parses it; render/imu.py simulates it).

    ``rate_hz``: samples a second; ``T_rig_imu``: the IMU's pose in the rig (X_rig = T_rig_imu
    X_imu, metres); ``gravity``: world coordinates, m/s^2 (IMU_DEFAULT_GRAVITY for y down);
    Kalibr's four continuous-time noise values (accelerometer m/s^2/sqrt(Hz) and
    m/s^3/sqrt(Hz), gyroscope rad/s/sqrt(Hz) and rad/s^2/sqrt(Hz)); the biases at the first
    sample (m/s^2, rad/s). The noise's seed comes from the spec's seed when it is simulated
    (render/dataset_format.py: imu_seed), so ``--seed`` reseeds it too."""

    rate_hz: float
    T_rig_imu: np.ndarray = field(repr=False)
    gravity: tuple[float, float, float] = IMU_DEFAULT_GRAVITY
    accelerometer_noise_density: float = 0.0
    accelerometer_random_walk: float = 0.0
    gyroscope_noise_density: float = 0.0
    gyroscope_random_walk: float = 0.0
    accel_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gyro_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class DatasetInfo:
    """The spec's ``[dataset]`` table: what the dataset card (README.md) says about who made
    the dataset and how it may be used. It makes no pixel, so the run key leaves it out."""

    license: str | None = None  # an SPDX license expression, "CC-BY-4.0"
    authors: tuple[str, ...] = ()
    description: str = ""

    def record(self) -> dict[str, Any]:
        """dataset.json's ``dataset`` entry."""
        return {"license": self.license, "authors": list(self.authors),
                "description": self.description}


@dataclass(frozen=True)
class CameraTiming:
    """A camera's clock and shutter (render/spec_cameras.py: parse_timing). Seconds.

    ``time_offset``: Kalibr's ``timeshift_cam_imu``, t_imu = t_cam + time_offset (the frame
    stamped t_cam shows the world at IMU/world time t_cam + time_offset); ``exposure``: each
    row's exposure, centred on the row's time (0: an instant); ``shutter``: "global" or
    "rolling"; ``line_delay``: s a row (rolling only; row r's time is t_frame + r line_delay,
    Kalibr's RollingShutter model)."""

    time_offset: float = 0.0
    exposure: float = 0.0
    shutter: str = "global"
    line_delay: float = 0.0

    @property
    def trivial(self) -> bool:
        """True for the default: a global shutter, an instant, no offset (the old render)."""
        return self == CameraTiming()

    @property
    def rolling(self) -> bool:
        """True for a rolling shutter."""
        return self.shutter == "rolling"


@dataclass(frozen=True)
class RigCamera:
    """One camera of a rig (a spec's ``[[cameras]]`` entry): its name, which is also its
    folder in the dataset (``cam0/images``, ...), its model and its pose in the rig,
    T_rig_cam (X_rig = T_rig_cam X_cam; OpenCV camera frame, metres)."""

    name: str
    camera: CameraModelBase
    T_rig_cam: np.ndarray = field(default_factory=lambda: np.eye(4))
    timing: CameraTiming = field(default_factory=CameraTiming)
    """Its clock and shutter (the default: global, instant, offset 0)."""
    lens: Lens = field(default_factory=Lens)
    """Its lens effects (render/spec_lens.py; the default: none, a pinhole)."""


@dataclass(frozen=True)
class DatasetSpec:
    """A parsed spec. ``camera`` is the camera of a one-camera spec (``[camera]``) and the
    first camera of a rig; ``rig`` holds every camera of a rig (``[[cameras]]``), None for a
    one-camera spec, whose views are the camera's poses (a rig's are the rig's, T_world_rig).
    """

    name: str
    description: str
    seed: int
    camera: CameraModelBase
    render: RenderSettings
    response: Response
    scene: SceneSettings
    targets: tuple[PlacedTarget, ...]
    views: AroundTargetViews | ListedViews | MotionViews | TrajectoryViews
    source: dict[str, Any] = field(repr=False, default_factory=dict)
    inputs: dict[str, dict[str, str]] = field(repr=False, default_factory=dict)
    """Files the spec names -> {"sha256": hex digest, "text": their text} (see the module)."""
    base: Path | None = field(repr=False, default=None)
    """The folder the spec's file names are relative to (None: the current folder)."""
    info: DatasetInfo | None = field(repr=False, default=None)
    """The ``[dataset]`` table (licence, authors, description), None when the spec has none."""
    spec_file: str | None = field(repr=False, default=None)
    """The spec file's name when it was read from one (the dataset card names it)."""
    rig: tuple[RigCamera, ...] | None = None
    """A rig's cameras, in the spec's order (``camera`` is the first one's); None: one camera."""
    imu: ImuSettings | None = None
    """The ``[imu]`` table (render/spec_imu.py): an IMU on the rig, None when there is none."""
    camera_timing: CameraTiming = field(default_factory=CameraTiming)
    """The one camera's clock and shutter (``[camera]``); a rig's are its cameras' own."""
    camera_lens: Lens = field(default_factory=Lens)
    """The one camera's lens (``[camera.lens]``); a rig's are its cameras' own."""

    @property
    def frame_cameras(self) -> tuple[RigCamera, ...]:
        """The cameras every pose is rendered with: the rig's, or the one camera as a rig of
        one whose name is "" (its frames keep the one-camera layout: ``images/``, ...)."""
        if self.rig is not None:
            return self.rig
        return (RigCamera(name="", camera=self.camera, timing=self.camera_timing,
                          lens=self.camera_lens),)

    def input_path(self, name: str) -> Path:
        """Where the file the spec names ``name`` is (relative to the spec's folder)."""
        return (self.base or Path()) / name
