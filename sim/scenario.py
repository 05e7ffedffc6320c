"""Scenario schema: one TOML file describes sensor, laser, detector, atmosphere, target
and run (pydantic v2, unknown keys rejected), and optionally more objects in the scene
(``[[objects]]``: distractors and clutter, :class:`SceneObject`) besides the tracked target.

Defaults are the paper's system (Guo et al., Drones 2025, 9, 85: 64 x 64 Gm-APD,
1.8 deg FOV, 1064 nm, 20 kHz) where it gives them; everything else is a documented
assumption (see each field's ``description``). The paper's laser is
"peak power less than 10 W"; with 10 W x 5 ns (53 nJ per pulse) and a 100 mm aperture
the lidar equation (docs/physics.md#lidar-equation) gives ~4 signal photoelectrons per pulse in a pixel
filled by the drone's body at 51 m (saturating the Gm-APD) and ~5e-3 at 700 m in the
single pixel the drone then covers, against ~0.7 (2219 lux) to ~1.1 (3600 lux)
background events per 200 ns gate.

Mesh paths (``target.mesh``): an absolute path is used as it is; a relative one resolves
against the repository root first (``mesh = "meshes/iris.stl"``, the meshes shipped in
``meshes/``), then against the scenario file's directory (or, for a mapping validated
without a file, the working directory). The validated scenario holds the resolved path.

Errors are :class:`ScenarioError` whose message names the field path and the reason,
e.g. ``laser.pulse_width_ns: must be > 0, got -5``.
"""
from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Annotated, ClassVar, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, ValidationInfo, model_validator

from .constants import C_M_PER_S
from .flight import FlightConfig, trajectory


REPOSITORY_ROOT = Path(__file__).resolve().parent.parent
"""The repository root (``scenes/``, ``meshes/``): relative mesh paths resolve against it first."""


class ScenarioError(ValueError):
    """A scenario (or any input file) is malformed; the message names the field."""


Vec3 = Annotated[tuple[float, float, float], Field(description="x, y, z in metres (world: x east, y north, z up)")]
Pos = Annotated[float, Field(gt=0)]
Frac = Annotated[float, Field(gt=0, le=1)]


class _Section(BaseModel):
    # allow_inf_nan=False: every float field and every vector element must be finite (TOML
    # reads ``inf`` and ``nan``); the one field where inf means something opts back in
    model_config = ConfigDict(extra="forbid", validate_default=True, frozen=True, allow_inf_nan=False)
    # Fields added after stores existed: left out of model_dump while they hold their
    # default, so that the dump (and a store's fingerprint) of an older scenario is unchanged.
    _omit_if_default: ClassVar[frozenset[str]] = frozenset()

    def model_dump(self, **kwargs) -> dict:
        out = super().model_dump(**kwargs)
        _omit_defaults(self, out)
        return out


def _omit_defaults(model: _Section, out: dict) -> None:
    """Drop ``model._omit_if_default`` fields holding their default from the dump ``out``,
    in nested sections too (in place)."""
    fields = type(model).model_fields
    for name in model._omit_if_default:
        if name in out and getattr(model, name) == fields[name].get_default(call_default_factory=True):
            del out[name]
    for name in fields:
        v, o = getattr(model, name), out.get(name)
        if isinstance(v, _Section) and isinstance(o, dict):
            _omit_defaults(v, o)
        elif isinstance(v, tuple) and isinstance(o, (list, tuple)):
            for vi, oi in zip(v, o):
                if isinstance(vi, _Section) and isinstance(oi, dict):
                    _omit_defaults(vi, oi)


class SensorConfig(_Section):
    fov_deg: float = Field(1.8, gt=0, lt=90, description="full field of view, square [deg] (paper: 1.8)")
    pixels: int = Field(64, ge=2, le=1024, description="array is pixels x pixels (paper: 64)")
    aperture_diameter_m: float = Field(0.1, gt=0, le=2, description="receiver aperture diameter [m] (assumption)")
    optics_transmission: Frac = Field(0.8, description="receiver optics transmission, filter excluded (assumption)")
    filter_bandwidth_nm: float = Field(0.5, gt=0, le=200, description="band-pass filter FWHM [nm] (assumption)")
    filter_transmission: Frac = Field(1.0, description="peak transmission of the band-pass filter, on signal, haze backscatter and background alike (1: an ideal filter, the default; 0.5-0.9 for 0.5-1 nm interference filters)")
    focus_distance_m: float | None = Field(None, gt=0, description="range the receiver is focused at [m] (inf: focused at infinity); a return from range R is blurred by a disc of angular diameter D |1/R - 1/R_focus| (geometric optics); unset: ideal imaging, no defocus")
    diffraction: bool = Field(False, description="blur the signal image with the Airy pattern of the aperture (first zero at 1.22 lambda / D; 13 urad for 100 mm at 1064 nm, 0.03 px); false: no diffraction")
    position_m: Vec3 = (0.0, 0.0, 50.0)
    look_at_m: Vec3 = (0.0, 51.0, 50.0)
    up: Vec3 = (0.0, 0.0, 1.0)

    _omit_if_default: ClassVar[frozenset[str]] = frozenset({"filter_transmission", "focus_distance_m", "diffraction"})

    @property
    def receiver_transmission(self) -> float:
        """eta_rx = optics_transmission * filter_transmission: the receiver's transmission
        at the laser line, for signal, backscatter and background alike."""
        return self.optics_transmission * self.filter_transmission

    @property
    def ifov_rad(self) -> float:
        """Instantaneous FOV of one pixel [rad]: fov / pixels (paper Eq. 18)."""
        return math.radians(self.fov_deg) / self.pixels

    @property
    def ifov_deg(self) -> float:
        """Instantaneous FOV of one pixel [deg]: fov / pixels (what a tracker's frame carries)."""
        return self.fov_deg / self.pixels

    @property
    def pixel_solid_angle_sr(self) -> float:
        """Solid angle of one pixel ``Omega_pix = ifov^2`` [sr]."""
        ifov = self.ifov_rad
        return ifov * ifov

    @property
    def aperture_area_m2(self) -> float:
        return math.pi * (self.aperture_diameter_m / 2) ** 2

    @model_validator(mode="after")
    def _look_somewhere(self):
        d = [b - a for a, b in zip(self.position_m, self.look_at_m)]
        n = math.sqrt(sum(c * c for c in d))
        if n == 0:
            raise ValueError("look_at_m: must differ from position_m")
        cross = (d[1] * self.up[2] - d[2] * self.up[1], d[2] * self.up[0] - d[0] * self.up[2], d[0] * self.up[1] - d[1] * self.up[0])
        if math.sqrt(sum(c * c for c in cross)) < 1e-9 * n:
            raise ValueError("up: must not be parallel to the viewing direction")
        return self


_POWER_FIELDS = ("peak_power_w", "pulse_energy_j", "average_power_w")
PULSE_ENERGY_PER_PEAK_POWER_FWHM = math.sqrt(math.pi / (4 * math.log(2)))  # E_p = 1.0645 P tau (Gaussian pulse)


class LaserConfig(_Section):
    """The ``[laser]`` table. The pulse is given by exactly one of ``peak_power_w``
    (default 10 W, the paper's "< 10 W peak"), ``pulse_energy_j`` or ``average_power_w``
    (= E_p * repetition_hz); the latter two are converted to the peak power of the
    Gaussian pulse (``P = E_p / (1.0645 tau)``), which is what the scenario stores, so a
    scenario's dump and fingerprint hold one canonical field and ``pulse_energy_j`` is
    always derived from it."""

    wavelength_nm: float = Field(1064.0, ge=200, le=20000, description="laser wavelength [nm] (paper: 1064)")
    peak_power_w: float = Field(10.0, gt=0, description="peak power [W] (paper: < 10 W); or give pulse_energy_j [J] or average_power_w [W] instead (exactly one of the three)")
    pulse_width_ns: float = Field(5.0, gt=0, le=1000, description="Gaussian pulse FWHM [ns] (assumption; paper gives none)")
    repetition_hz: float = Field(20_000.0, gt=0, description="pulse repetition frequency [Hz] (paper: 20 kHz)")
    divergence_deg: float = Field(2.6, gt=0, lt=180, description="full angle of the flood-illumination cone [deg] (assumption: 2.6 deg covers the diagonal of the 1.8 deg square FOV)")
    transmission: Frac = Field(0.9, description="transmitter optics transmission (assumption)")
    profile: Literal["tophat", "gaussian"] = Field("tophat", description="beam profile: top-hat cone, or Gaussian with 1/e^2 full angle = divergence")

    @model_validator(mode="before")
    @classmethod
    def _one_power(cls, data):
        """Accept ``pulse_energy_j`` or ``average_power_w`` in place of ``peak_power_w``."""
        if not isinstance(data, dict):
            return data
        given = [k for k in _POWER_FIELDS if k in data]
        if len(given) > 1:
            raise ValueError(f"{given[1]}: give only one of laser.peak_power_w, laser.pulse_energy_j, "
                             f"laser.average_power_w (got {' and '.join(given)})")
        if not given or given[0] == "peak_power_w":
            return data
        name = given[0]
        data = dict(data)
        value = data.pop(name)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{name}: must be a number, got {value!r}")
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name}: must be finite and > 0, got {value!r}")
        width, rep = data.get("pulse_width_ns", 5.0), data.get("repetition_hz", 20_000.0)
        if (isinstance(width, bool) or not isinstance(width, (int, float)) or not width > 0
                or isinstance(rep, bool) or not isinstance(rep, (int, float)) or not rep > 0):
            return {**data, "peak_power_w": value}  # the field validators name the bad width / rate
        energy = value if name == "pulse_energy_j" else value / rep
        data["peak_power_w"] = energy / (width * 1e-9 * PULSE_ENERGY_PER_PEAK_POWER_FWHM)
        return data

    @property
    def pulse_energy_j(self) -> float:
        """E_p = P tau sqrt(pi / (4 ln 2)) for a Gaussian pulse of FWHM tau [J]."""
        return self.peak_power_w * self.pulse_width_ns * 1e-9 * math.sqrt(math.pi / (4 * math.log(2)))

    @property
    def average_power_w(self) -> float:
        """Mean optical power E_p * repetition_hz [W]."""
        return self.pulse_energy_j * self.repetition_hz

    @property
    def pulse_sigma_s(self) -> float:
        return self.pulse_width_ns * 1e-9 / (2 * math.sqrt(2 * math.log(2)))


class DetectorConfig(_Section):
    pde: Frac = Field(0.3, description="photon detection efficiency (typical InGaAsP at 1.06 um: 20-40 %)")
    fill_factor: Frac = Field(0.7, description="fill factor with microlenses (> 70 %)")
    dark_count_rate_hz: float = Field(10_000.0, ge=0, description="dark count rate per pixel [Hz] (2-20 kHz typical)")
    hot_pixel_fraction: float = Field(0.005, ge=0, le=1, description="fraction of pixels with raised DCR (assumption)")
    hot_pixel_rate_hz: float = Field(2.0e6, ge=0, description="DCR of a hot pixel [Hz] (assumption)")
    dead_pixel_fraction: float = Field(0.001, ge=0, le=1, description="fraction of pixels that never fire (assumption)")
    tdc_bin_ps: float = Field(500.0, gt=0, description="TDC bin width [ps] (64x64 ROIC: < 1 ns)")
    gate_start_m: float = Field(40.0, ge=0, description="range at the start of the gate [m]")
    gate_width_m: float = Field(30.0, gt=0, description="range extent of the gate [m] (30 m = 400 bins of 500 ps)")
    timing_jitter_ps: float = Field(300.0, ge=0, description="detector timing jitter, Gaussian SIGMA [ps] (assumption: not published for 64x64 arrays)")
    crosstalk_probability: float = Field(0.02, ge=0, lt=0.25, description="probability that a firing pixel fires each 4-neighbour in the same pulse (assumption)")
    pulses_per_frame: int = Field(200, ge=1, le=1_000_000, description="M laser pulses accumulated into one frame")
    mode: Literal["histogram", "events"] = Field("histogram", description="sampling: frame histograms, or raw per-pulse events")
    gate_tracking: bool = Field(False, description="centre the gate on the target's true range each frame (a range-gate servo); gate_start_m is then ignored")

    @property
    def tdc_bin_s(self) -> float:
        """TDC bin width [s]."""
        return self.tdc_bin_ps * 1e-12

    @property
    def bin_width_m(self) -> float:
        """Range extent of one TDC bin, ``c dt / 2`` [m]."""
        return C_M_PER_S * self.tdc_bin_s / 2

    @property
    def n_bins(self) -> int:
        """K = gate width / range bin (``bin_width_m``)."""
        return int(round(self.gate_width_m / self.bin_width_m))

    @property
    def gate_start_s(self) -> float:
        return 2 * self.gate_start_m / C_M_PER_S

    @model_validator(mode="after")
    def _gate_holds_bins(self):
        bin_m = self.bin_width_m
        if self.gate_width_m < bin_m:
            raise ValueError(f"gate_width_m: gate shorter than one TDC bin ({bin_m:.4g} m), got {self.gate_width_m}")
        if self.n_bins > 100_000:
            raise ValueError(f"gate_width_m: gate holds {self.n_bins} TDC bins, more than 100000")
        return self


class AtmosphereConfig(_Section):
    visibility_km: float = Field(3.0, gt=0, allow_inf_nan=True, description="meteorological visibility [km]; inf for no extinction (paper: < 3 km)")
    illuminance_lux: float = Field(2219.0, ge=0, le=200_000, description="ambient illuminance [lux] (paper: 2219, cloudy)")
    sky: Literal["overcast", "clear"] = "overcast"
    sun_elevation_deg: float = Field(45.0, ge=-90, le=90, description="sun elevation for a clear sky [deg]")
    sun_azimuth_deg: float = Field(180.0, ge=-360, le=360, description="sun azimuth from north towards east [deg]")
    sky_distribution: Literal["uniform", "cie"] = Field("uniform", description="angular distribution of the ambient light: 'uniform' (default) a uniform dome over the whole sphere that lights every surface alike; 'cie' the CIE standard overcast sky (Moon-Spencer, horizon a third of the zenith) or CIE standard clear sky with the sun, seen per pixel direction, a flat ground of ground_albedo below the horizon (z = 0), and surfaces lit by the sky above and the ground below them")
    ground_albedo: float = Field(0.3, ge=0, le=1, description="Lambertian albedo of the ground at the laser wavelength (sky_distribution = 'cie' only; assumption: 0.3, between soil ~0.25 and grass ~0.45 at 1064 nm)")
    backscatter: bool = Field(False, description="add the single-scatter return of the haze between the sensor and the end of the gate (volume backscatter = extinction / lidar_ratio_sr) to the flux per TDC bin; false: no backscatter")
    lidar_ratio_sr: float = Field(50.0, gt=0, le=200, description="extinction-to-backscatter (lidar) ratio S [sr] of the haze (default 50 sr: continental aerosol at 1064 nm, 30-70 sr; fog ~20 sr; Ansmann and Muller, Lidar, Springer 2005, ch. 4)")

    _omit_if_default: ClassVar[frozenset[str]] = frozenset({"sky_distribution", "ground_albedo", "backscatter", "lidar_ratio_sr"})


class TargetConfig(_Section):
    model: str | None = Field(None, description="built-in target name (sim.targets.names())")
    mesh: Path | None = Field(None, description="external mesh file (STL, OBJ, PLY)")
    mesh_unit: Literal["m", "cm", "mm", "in"] = "m"
    mesh_scale: float = Field(1.0, gt=0)
    reflectance: Frac = Field(0.3, description="Lambertian reflectance at the laser wavelength")
    size_m: float = Field(1.0, gt=0, description="plate side or sphere diameter [m] (built-in validation targets)")
    position_m: Vec3 = (0.0, 51.0, 50.0)
    orientation_deg: Vec3 = Field((0.0, 0.0, 0.0), description="yaw (about +z), pitch (about +x), roll (about +y) [deg]")
    body_reflectance: Frac | None = Field(None, description="vehicles (elf4, fixed-wing, bird, balloon): body reflectance at the laser wavelength; unset: the model's documented value (elf4 white polycarbonate 0.55)")
    propeller_reflectance: Frac | None = Field(None, description="propeller reflectance at the laser wavelength; unset: the model's (elf4 polypropylene 0.40)")
    propeller_rpm: float | None = Field(None, ge=0, le=100_000, description="rotor speed [rev/min]; unset: the model's (elf4 5500, hover)")
    propeller_blur: Literal["disc", "blades"] = Field("disc", description="propellers within a frame: time-averaged swept disc, or the blades at each instant")
    flap_hz: float | None = Field(None, gt=0, le=50, description="bird wing-beat frequency [Hz]; unset: 4")
    width_m: float | None = Field(None, gt=0, le=1000, description="building: facade width; tree-line: length of the line [m]; unset: the model's (40 m)")
    height_m: float | None = Field(None, gt=0, le=500, description="building: facade height; tree-line: mean tree height [m]; unset: the model's (building 60 m, trees 10 m)")
    layout_seed: int | None = Field(None, ge=0, lt=2**32, description="tree-line: seed of the trees' sizes and spacing; unset: 0")

    _omit_if_default: ClassVar[frozenset[str]] = frozenset({"width_m", "height_m", "layout_seed"})
    # the clutter's fields and the models that use them (any other model or a mesh: an error)
    _CLUTTER_FIELDS: ClassVar[dict[str, tuple[str, ...]]] = {
        "width_m": ("building", "tree-line"), "height_m": ("building", "tree-line"), "layout_seed": ("tree-line",)}

    @model_validator(mode="after")
    def _one_source(self):
        if (self.model is None) == (self.mesh is None):
            raise ValueError("model: give exactly one of target.model or target.mesh")
        if self.model is not None:
            # start-up: sim.targets (the registry lives with the generators) imports trimesh,
            # 3-5 s of `python -X importtime -c "import sim.targets"` on the shared 2-core machine,
            # which `import sim`, `gmapd scenes` and store readers do not need
            from . import targets

            if self.model not in targets.names():
                raise ValueError(f"model: unknown target model {self.model!r}; known: {', '.join(targets.names())}")
        if self.mesh is not None and not Path(self.mesh).is_file():
            where = "" if Path(self.mesh).is_absolute() else " (relative to the repository root or the scenario's directory)"
            raise ValueError(f"mesh: file does not exist: {self.mesh}{where}")
        for name, models in self._CLUTTER_FIELDS.items():
            if getattr(self, name) is not None and self.model not in models:
                got = f"model {self.model!r}" if self.model is not None else "a mesh"
                raise ValueError(f"{name}: only used by model{'s' if len(models) > 1 else ''} {', '.join(models)}, got {got}")
        return self


class RenderConfig(_Section):
    spp: int = Field(64, ge=1, le=65536, description="samples per pixel (pixel-area integration of coverage)")
    max_depth: int = Field(2, ge=2, le=16, description="path depth; 2 = single bounce (camera-surface-laser)")
    variant: Literal["llvm_ad_mono", "cuda_ad_mono", "scalar_mono"] = "llvm_ad_mono"
    crop: bool = Field(True, description="render only the window where the target can return")
    crop_margin_px: int = Field(2, ge=0, le=64)


class RunConfig(_Section):
    frames: int = Field(1, ge=1, le=10_000_000)
    seed: int = Field(0, ge=0, lt=2**63)


def _pointing_field(flight: FlightConfig | None) -> str | None:
    """The first set field of ``flight`` that moves the sensor's pointing (``follow_lag_s``,
    ``look_at_schedule``), or None (no flight, or one that leaves the pointing alone)."""
    if flight is None:
        return None
    for name in ("follow_lag_s", "look_at_schedule"):
        if getattr(flight, name) is not None:
            return name
    return None


class SceneObject(_Section):
    """One more object in the scene (TOML ``[[objects]]``): a distractor or clutter that
    returns light and occludes, but is not the tracked target (``Scenario.target``).

    ``target`` places it (``position_m``, ``orientation_deg``) when ``flight`` is unset
    (static); ``flight`` moves it like the primary's flight (seeded apart from it)."""

    name: str = Field("", description="label (truth arrays are in [[objects]] order)")
    role: Literal["distractor", "clutter"] = Field("distractor", description="distractor: a moving look-alike (a second drone, a bird); clutter: background (a building, trees); a label only")
    target: TargetConfig
    flight: FlightConfig | None = Field(None, description="trajectory (sim.flight); unset: static at target.position_m")

    @model_validator(mode="after")
    def _no_pointing(self):
        name = _pointing_field(self.flight)
        if name is not None:
            raise ValueError(f"flight.{name}: the sensor pointing follows the primary target's [flight] only")
        return self


class ServoConfig(_Section):
    """The ``[servo]`` table: a closed-loop pointing servo (:mod:`sim.servo`,
    :mod:`sim.closed_loop`). The in-loop ``tracker`` runs on each frame as it is simulated
    and its estimate steers a two-axis (azimuth, elevation) gimbal; frames then depend on
    each other and are simulated in order, in-process. Unset: the open-loop sensor.
    The simulator knows no tracker registry: the name is checked, and the tracker created,
    where trackers are known (:func:`benchmarks.simulation.loop_tracker`)."""

    tracker: str = Field("range-gated", description="registered tracker that steers the sensor (tracker.names()); one that needs a first box gets the true box of the first frame the target is visible in (an operator's designation)")
    max_rate_deg_s: float = Field(20.0, gt=0, le=1000, description="gimbal rate limit per axis [deg/s] (assumption: a light counter-UAS pan-tilt head)")
    max_accel_deg_s2: float = Field(60.0, gt=0, le=100_000, description="gimbal acceleration limit per axis [deg/s^2] (assumption)")
    latency_s: float = Field(0.02, ge=0, le=1, description="delay from the end of a frame to the servo applying the command computed from it [s] (readout, tracking, bus)")
    kp_per_s: float = Field(20.0, gt=0, le=1000, description="proportional gain of the position loop [1/s]")
    alpha: Frac = Field(0.5, description="alpha-beta filter position gain on the measured target angles")
    beta: float = Field(0.15, ge=0, lt=2, description="alpha-beta filter rate gain (stable for beta < 4 - 2 alpha, which alpha <= 1 and beta < 2 ensure)")
    feedforward: bool = Field(True, description="feed the filtered target rate forward and extrapolate the reference over the latency; false: position loop on the last measured angle (no rate, no extrapolation), held while coasting")
    coast_s: float = Field(0.5, ge=0, le=60, description="after the tracker loses the target, follow the predicted motion this long [s], then brake and hold")
    substep_s: float = Field(1e-3, gt=0, le=0.1, description="integration step of the gimbal [s]")


class Scenario(_Section):
    name: str = "scenario"
    description: str = ""
    sensor: SensorConfig
    laser: LaserConfig
    detector: DetectorConfig
    atmosphere: AtmosphereConfig
    target: TargetConfig
    render: RenderConfig = RenderConfig()
    run: RunConfig = RunConfig()
    flight: FlightConfig | None = Field(None, description="trajectory (sim.flight); unset: static at target.position_m")
    objects: tuple[SceneObject, ...] = Field((), description="more objects in the scene ([[objects]]): distractors and clutter; the truth is the primary target's")

    servo: ServoConfig | None = Field(None, description="closed-loop pointing servo ([servo], sim.closed_loop); unset: open loop")

    _omit_if_default: ClassVar[frozenset[str]] = frozenset({"objects", "servo"})

    @property
    def frame_time_s(self) -> float:
        """Frame time = pulses_per_frame / repetition_hz [s]."""
        return self.detector.pulses_per_frame / self.laser.repetition_hz

    @model_validator(mode="after")
    def _cross_checks(self, info: ValidationInfo):
        period_m = C_M_PER_S / self.laser.repetition_hz / 2
        gate_end = self.detector.gate_start_m + self.detector.gate_width_m
        if gate_end > period_m:
            raise ValueError(f"detector.gate_width_m: gate ends at {gate_end:.1f} m, beyond the unambiguous range {period_m:.1f} m of laser.repetition_hz")
        name = _pointing_field(self.flight)
        if self.servo is not None and name is not None:
            raise ValueError(f"servo: cannot be combined with flight.{name} (the servo steers the sensor); remove one of them")
        if (info.context or {}).get("geometry", True):
            _check_geometry(self)
        return self


MIN_RANGE_M = 1.0
"""Nearest the target may come to the sensor [m]: nearer, the aperture is inside or against
the target (and the lidar equation's far field is long gone)."""
GATE_MARGIN_M = 5.0
"""How far the target's reference point may lie outside the range gate and still return
into it [m]: its own depth and the pulse's tail (a 5 ns pulse is 0.75 m FWHM)."""
_EXTENDED_MODELS = ("building", "tree-line")  # surfaces, not a point to range to
_GEOMETRY_SAMPLES = 2000  # frame times sampled over the run for the checks below


def _where_field(scn: "Scenario") -> str:
    """The scenario field that says where the target is (named in geometry errors)."""
    f = scn.flight
    if f is None:
        return "target.position_m"
    if f.kind == "waypoints":
        return "flight.waypoints_m"
    if f.kind in ("hover", "turn"):
        return "flight.position_m" if f.position_m is not None else "target.position_m"
    if f.kind == "drift":
        return "flight.range_m" if f.range_m is not None else "target.position_m"
    return "flight.start_range_m" if f.kind == "approach" else "flight.end_range_m"


def _check_geometry(scn: "Scenario") -> None:
    """Reject geometry that cannot render, before any output: the target's path (its flight,
    or its static position), sampled at up to ``_GEOMETRY_SAMPLES`` frame times over the
    run, must keep ``MIN_RANGE_M`` from the sensor, be in front of the sensor (the pointing
    of that frame; a servo's initial pointing) in at least one frame and, with a fixed gate,
    come within ``GATE_MARGIN_M`` of the range gate in at least one frame.

    Raises
    ------
    ValueError
        Naming the field that places the target (or the gate field) and the distances.
    """
    where = _where_field(scn)
    traj = trajectory(scn)  # a flight whose path cannot be built raises, naming its field
    n = scn.run.frames
    k = np.unique(np.linspace(0, n - 1, min(n, _GEOMETRY_SAMPLES)).round())
    t = (k + 0.5) * scn.frame_time_s
    p = traj.sample(t)["position_m"]
    s = np.asarray(scn.sensor.position_m, float)
    rng_m = np.linalg.norm(p - s, axis=1)
    i = int(np.argmin(rng_m))
    if rng_m[i] < MIN_RANGE_M:
        at = "" if scn.flight is None else f" at t = {t[i]:.3g} s"
        raise ValueError(f"{where}: the target is {rng_m[i]:.3g} m from the sensor (sensor.position_m){at}; "
                         f"it must stay at least {MIN_RANGE_M:g} m away")
    if scn.target.model in _EXTENDED_MODELS:
        return
    if scn.servo is None:
        look = np.array([traj.look_at(float(ti)) for ti in t])
    else:
        look = np.broadcast_to(np.asarray(scn.sensor.look_at_m, float), p.shape)
    if not np.any(np.einsum("ij,ij->i", p - s, look - s) > 0):
        pointing = "flight.look_at_schedule" if scn.flight is not None and scn.flight.look_at_schedule else "sensor.look_at_m"
        raise ValueError(f"{where}: the target is behind the sensor (sensor.position_m, looking at "
                         f"{pointing}) in every frame")
    det = scn.detector
    if det.gate_tracking:
        return
    g0, g1 = det.gate_start_m, det.gate_start_m + det.gate_width_m
    if rng_m.min() > g1 + GATE_MARGIN_M:
        raise ValueError(f"detector.gate_width_m: the gate ends at {g1:.4g} m (gate_start_m + gate_width_m), "
                         f"before the target ({where}) comes nearer than {rng_m.min():.4g} m; widen the gate, "
                         f"move it or set detector.gate_tracking")
    if rng_m.max() < g0 - GATE_MARGIN_M:
        raise ValueError(f"detector.gate_start_m: the gate starts at {g0:.4g} m, beyond the target ({where}), "
                         f"which is never farther than {rng_m.max():.4g} m; move the gate or set detector.gate_tracking")


_REQUIRED = ("sensor", "laser", "detector", "atmosphere", "target")


def _format_error(err: dict) -> str:
    loc = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in err["loc"]).lstrip(".")
    kind = err["type"]
    ctx = err.get("ctx") or {}
    got = err.get("input")
    if kind == "finite_number":
        return f"{loc}: must be a finite number, got {got!r}"
    if kind == "missing":
        return f"{loc}: required field is missing"
    if kind == "extra_forbidden":
        return f"{loc}: unknown key"
    if kind in ("greater_than", "greater_than_equal", "less_than", "less_than_equal"):
        op = {"greater_than": ">", "greater_than_equal": ">=", "less_than": "<", "less_than_equal": "<="}[kind]
        bound = next(iter(ctx.values()))
        return f"{loc}: must be {op} {bound:g}, got {got!r}"
    if kind == "value_error":
        msg = str(ctx.get("error", err["msg"]))
        head, _, rest = msg.partition(": ")
        if rest and " " not in head:  # validator named a sub-field
            return f"{loc + '.' if loc else ''}{head}: {rest}"
        return f"{loc}: {msg}"
    return f"{loc}: {err['msg'].lower()}, got {got!r}"


def scenario_from_dict(data: dict, *, source: str = "<dict>", base_dir: Path | None = None,
                       geometry: bool = True) -> Scenario:
    """Validate a parsed scenario mapping. Relative mesh paths resolve against the
    repository root, then ``base_dir`` (default: the working directory; see the module
    docstring). ``geometry=False`` skips the checks that the geometry can render (sensor
    clear of the target, target in front, gate reaching it): for a scenario a store
    already holds.

    Raises
    ------
    ScenarioError
        Naming the first offending field path and the reason.
    """
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: a scenario must be a table, got {type(data).__name__}")
    for section in _REQUIRED:
        if section not in data:
            raise ScenarioError(f"{source}: {section}: required section is missing")

    def resolve(tgt):
        if isinstance(tgt, dict) and isinstance(tgt.get("mesh"), str):
            return {**tgt, "mesh": resolve_mesh_path(tgt["mesh"], base_dir)}
        return tgt

    data = {**data, "target": resolve(data.get("target"))}
    if isinstance(data.get("objects"), list):
        data["objects"] = [{**o, "target": resolve(o.get("target"))} if isinstance(o, dict) and "target" in o else o
                           for o in data["objects"]]
    try:
        return Scenario.model_validate(data, context={"geometry": geometry})
    except ValidationError as exc:
        raise ScenarioError(f"{source}: {_format_error(exc.errors()[0])}") from None


def resolve_mesh_path(mesh: str, base_dir: Path | None = None) -> str:
    """``mesh`` as it is when absolute; else the first existing of ``REPOSITORY_ROOT /
    mesh`` and ``base_dir / mesh`` (``base_dir`` None: the working directory); else
    ``mesh`` unchanged (validation then names it as missing)."""
    p = Path(mesh)
    if p.is_absolute():
        return mesh
    for root in (REPOSITORY_ROOT, Path.cwd() if base_dir is None else Path(base_dir)):
        if (root / p).is_file():
            return str(root / p)
    return mesh


def load_scenario(path: str | Path, **overrides) -> Scenario:
    """Load and validate a scenario TOML file.

    ``overrides`` are dotted field paths (``{"run.frames": 10}``) applied before validation.

    Raises
    ------
    ScenarioError
        Missing or unreadable file, TOML syntax error, or an invalid field (named).
    """
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(f"{path}: scenario file does not exist")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: TOML syntax error: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{path}: cannot read scenario: {exc}") from None
    data.setdefault("name", path.stem)
    for key, value in overrides.items():
        _set_dotted(data, key, value)
    return scenario_from_dict(data, source=str(path), base_dir=path.parent)


def _set_dotted(data: dict, key: str, value) -> None:
    parts = key.split(".")
    node = data
    for p in parts[:-1]:
        node = node.setdefault(p, {})
    if parts[-2:-1] == ["laser"] and parts[-1] in _POWER_FIELDS:
        for other in _POWER_FIELDS:  # a new pulse power replaces the one given before
            node.pop(other, None)
    node[parts[-1]] = value


def with_overrides(scn: Scenario, **overrides) -> Scenario:
    """A validated copy of ``scn`` with dotted-path overrides (``**{"run.seed": 3}``)."""
    data = scn.model_dump(mode="python")
    for key, value in overrides.items():
        _set_dotted(data, key, value)
    return scenario_from_dict(data, source=scn.name)
