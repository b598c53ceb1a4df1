"""kincal: robot kinematic calibration from partial pose measurements (ball-bar, position, pose).

Units everywhere: lengths in mm, angles in degrees (joint readings may be given in radians with
``units="rad"``), encoder scales unitless. Chucks, spheres and bars are numbered from 1, as in
kincal's CSV files. Every error is a :class:`KincalError` (a ``ValueError``) carrying the
library's message; file errors are :class:`FileFormatError` with ``path``, ``line``, ``field``.
"""

from os import PathLike
from typing import Any, Literal, Optional, Sequence, Union

import numpy as np
import numpy.typing as npt

__version__: str

StrPath = Union[str, PathLike[str]]
ArrayLike = npt.ArrayLike
Ids = Union[int, ArrayLike]

class KincalError(ValueError):
    """Bad input or a failed analysis; the message is the library's."""

class FileFormatError(KincalError):
    """A file that could not be read: where the problem is."""

    path: str
    line: Optional[int]
    field: Optional[str]

class Parameters:
    """The unknowns: names (``L3.x``, ``J2.offset``, ``bar460.offset``), units, values, fixed."""

    names: list[str]
    units: list[str]
    """``"mm"``, ``"deg"`` or ``"-"``."""
    values: npt.NDArray[np.float64]
    fixed: npt.NDArray[np.bool_]
    def __len__(self) -> int: ...
    def __getitem__(self, name: str) -> float: ...
    def to_dict(self) -> dict[str, dict[str, Any]]:
        """``{name: {"unit", "value", "fixed"}}``."""

class Model:
    """A serial robot ``T = L1 J1 ... Ln Jn L(n+1)``: joints, limits, every parameter's value."""

    @staticmethod
    def builtin(name: str) -> Model:
        """A built-in model: ``"puma560"``."""
    @staticmethod
    def from_toml(path: StrPath) -> Model: ...
    @staticmethod
    def from_toml_string(text: str, name: str = "<string>") -> Model: ...
    @staticmethod
    def from_urdf(
        path: StrPath,
        *,
        base_link: Optional[str] = None,
        tip_link: Optional[str] = None,
        root_in_world: Optional[Sequence[float]] = None,
    ) -> Model:
        """The chain from ``base_link`` (default: the root) to ``tip_link`` (default: the one
        leaf); ``root_in_world`` = (x, y, z mm, alpha, beta, gamma deg). Encoder scales come from
        ``<name>.scales.toml`` beside the file, if present."""
    def to_toml(self) -> str:
        """kincal model TOML (lossless)."""
    def to_urdf(self, robot_name: Optional[str] = None) -> str:
        """URDF text (encoder scales are in :meth:`scales_toml`)."""
    def scales_toml(self) -> str: ...
    @property
    def name(self) -> str: ...
    @property
    def n_joints(self) -> int: ...
    @property
    def joint_kinds(self) -> list[Literal["revolute", "prismatic"]]: ...
    @property
    def parameters(self) -> Parameters: ...
    def with_values(self, values: Sequence[float]) -> Model:
        """The same model with every parameter set (in ``parameters.units``)."""
    def forward_kinematics(
        self, q: ArrayLike, *, units: Literal["deg", "rad"] = "deg"
    ) -> npt.NDArray[np.float64]:
        """World-from-end-point transforms: ``(n, joints)`` in, ``(n, 4, 4)`` out (translation
        mm); one reading ``(joints,)`` gives ``(4, 4)``."""

class Fixture:
    """Chucks (world, mm), spheres (end-point frame, mm), ball-bars and noise sigmas."""

    @staticmethod
    def builtin(name: str) -> Fixture:
        """``"paper"``: 3 chucks, 3 spheres, bars bar460 and bar610."""
    @staticmethod
    def from_toml(path: StrPath) -> Fixture: ...
    @staticmethod
    def from_toml_string(text: str, name: str = "<string>") -> Fixture: ...
    def to_toml(self) -> str: ...
    @property
    def chucks_mm(self) -> npt.NDArray[np.float64]:
        """``(chucks, 3)``."""
    @property
    def spheres_mm(self) -> npt.NDArray[np.float64]:
        """``(spheres, 3)``."""
    @property
    def bars(self) -> list[dict[str, Any]]:
        """``[{"name", "reference_length_mm", "travel_mm"}]``."""
    @property
    def sigmas(self) -> dict[str, float]:
        """``{"ballbar_mm", "position_mm", "pose_position_mm", "pose_orientation_deg"}``."""
    @property
    def root_in_world(self) -> Optional[tuple[float, float, float, float, float, float]]: ...

class Readings:
    """One row per reading: joint readings and a ball-bar length, a position or a pose."""

    @staticmethod
    def from_csv(path: StrPath, model: Model, fixture: Fixture, *, check_units: bool = True) -> Readings:
        """kincal's measurement CSV (docs/formats.md)."""
    @staticmethod
    def from_arrays(
        model: Model,
        joints: ArrayLike,
        *,
        lengths_mm: Optional[ArrayLike] = None,
        positions_mm: Optional[ArrayLike] = None,
        poses: Optional[ArrayLike] = None,
        chuck: Optional[Ids] = None,
        sphere: Optional[Ids] = None,
        bar: Optional[Ids] = None,
        pose_id: Optional[Ids] = None,
        units: Literal["deg", "rad"] = "deg",
    ) -> Readings:
        """``joints`` (n, joints) deg (or rad) / mm; exactly one of ``lengths_mm`` (n,) with
        ``chuck``, ``sphere``, ``bar`` (default 1); ``positions_mm`` (n, 3) of ``sphere``
        (default 1); ``poses`` (n, 6): x, y, z mm and rotation vector rx, ry, rz deg."""
    def __len__(self) -> int: ...
    @property
    def n_joints(self) -> int: ...
    @property
    def joints(self) -> npt.NDArray[np.float64]: ...
    @property
    def lengths_mm(self) -> npt.NDArray[np.float64]:
        """NaN for readings that are not ball-bar lengths."""
    @property
    def chuck(self) -> npt.NDArray[np.int64]:
        """From 1; 0 where a reading has none."""
    @property
    def sphere(self) -> npt.NDArray[np.int64]: ...
    @property
    def bar(self) -> npt.NDArray[np.int64]: ...
    @property
    def pose_id(self) -> npt.NDArray[np.uint64]: ...
    @property
    def kinds(self) -> list[Literal["ballbar", "position", "pose"]]: ...
    @property
    def warnings(self) -> list[str]: ...
    def to_csv(self, model: Model, fixture: Fixture) -> str: ...

class CalibrationReport:
    """The library's ``CalibrationReport`` (the JSON of ``kincal calibrate --json``)."""

    @property
    def parameters(self) -> Parameters:
        """After calibration."""
    @property
    def initial_values(self) -> npt.NDArray[np.float64]: ...
    @property
    def sigmas(self) -> npt.NDArray[np.float64]:
        """Standard deviations (parameter units); NaN where fixed or undetermined."""
    @property
    def covariance(self) -> Optional[npt.NDArray[np.float64]]:
        """Of the free unknowns, in ``covariance_names`` order (units squared)."""
    @property
    def covariance_names(self) -> list[str]: ...
    @property
    def usable(self) -> bool: ...
    @property
    def verdict(self) -> str: ...
    @property
    def termination(self) -> str: ...
    @property
    def iterations(self) -> int: ...
    @property
    def trace(self) -> list[dict[str, Any]]: ...
    @property
    def held_fixed(self) -> list[str]: ...
    @property
    def residuals(self) -> list[dict[str, Any]]:
        """Per kind, mm or deg: count, mean, rms, max_abs, p50_abs, p90_abs, p99_abs."""
    @property
    def residuals_before(self) -> list[dict[str, Any]]: ...
    @property
    def outliers(self) -> list[dict[str, Any]]:
        """``[{"reading", "pose_id", "size_sigma", "size_mm"}]``, largest first."""
    def calibrated_model(self) -> Model: ...
    def to_dict(self) -> dict[str, Any]: ...
    def to_json(self) -> str: ...

class Identifiability:
    @property
    def rank(self) -> int: ...
    @property
    def max_identifiable(self) -> int: ...
    @property
    def singular_values(self) -> npt.NDArray[np.float64]: ...
    @property
    def free(self) -> list[str]: ...
    @property
    def fixed(self) -> list[str]: ...
    @property
    def notes(self) -> list[str]: ...
    def to_dict(self) -> dict[str, Any]: ...
    def to_json(self) -> str: ...

class Plan:
    @property
    def n_data(self) -> int: ...
    @property
    def n_via(self) -> int: ...
    @property
    def joints(self) -> npt.NDArray[np.float64]:
        """(points, joints), visiting order, deg / mm."""
    def report(self) -> dict[str, Any]: ...
    def to_csv(self) -> str: ...

class Simulation:
    readings: Readings
    truth: Model
    out_of_travel: list[int]

def calibrate(
    model: Model,
    fixture: Fixture,
    readings: Readings,
    *,
    fix: Sequence[str] = (),
    free: Sequence[str] = (),
    all_free: bool = False,
    identify_bar_offsets: bool = False,
    loss: Literal["squared", "huber", "cauchy"] = "squared",
    loss_scale: Optional[float] = None,
    max_iterations: Optional[int] = None,
    allow_partial: bool = False,
    outlier_threshold_sigma: float = 4.0,
    sigmas: Optional[dict[str, float]] = None,
) -> CalibrationReport:
    """The calibration workflow of ``kincal calibrate`` (GIL released while it runs)."""

def identifiability(
    model: Model,
    fixture: Fixture,
    readings: Readings,
    *,
    fix: Sequence[str] = (),
    free: Sequence[str] = (),
    identify_bar_offsets: bool = False,
    rank_tolerance: float = 1e-9,
    sigmas: Optional[dict[str, float]] = None,
) -> Identifiability: ...

def plan(
    model: Model,
    fixture: Fixture,
    *,
    bar: Union[str, int, None] = None,
    latitudes_deg: Optional[Sequence[float]] = None,
    longitudes_deg: Optional[Sequence[float]] = None,
    pairings: Optional[Sequence[tuple[int, int]]] = None,
    approach_deg: Optional[float] = None,
) -> Plan: ...

def simulate(
    model: Model,
    fixture: Fixture,
    plan: Optional[Plan] = None,
    *,
    random: Optional[int] = None,
    bar: Union[str, int, None] = None,
    seed: int = 1,
    readings_seed: Optional[int] = None,
    noise: Union[dict[str, float], Literal["none"], None] = None,
    tolerance: Union[dict[str, float], Literal["none"], None] = None,
) -> Simulation: ...

def validate(
    model: Model,
    fixture: Fixture,
    readings: Readings,
    *,
    reference: Optional[Model] = None,
    sigmas: Optional[dict[str, float]] = None,
) -> dict[str, Any]:
    """``{"model": [stats per kind], "reference": [...] or None}`` (mm, deg)."""
