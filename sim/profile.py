"""The twin profile (``configs/twins/*.yaml``): its schema and loader.

A profile names the errors the TRUE cell has against the nominal one (``errors``:
drawn by :func:`sim.truth.draw_truth`), the non-geometric effects of the arm and the
indicator (``effects``: repeatability, compliance, noise, quantisation, outliers,
drift) and the physics of the model (``physics``: time step, ASSUMED link masses and
rotor inertias, and how far the TRUE masses are off the robot file's nominal ones).
File units: mm and degrees, unit in the key.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field

from calib.io import load_yaml_mapping, validate

#: Defaults of the profile's physics: ASSUMED link masses (kg) of an 80 kg-payload arm,
#: joints 1..6 (the flange carries 6).
LINK_MASS_KG = (300.0, 180.0, 120.0, 45.0, 20.0, 8.0)
#: ASSUMED reflected rotor inertia (kg m^2) per joint (geared servo motors).
ARMATURE = (60.0, 60.0, 30.0, 5.0, 5.0, 2.0)


class Errors(BaseModel):
    """``errors:``: how far the TRUE cell is off the nominal one (sigmas of the draw)."""

    model_config = ConfigDict(extra="forbid")
    sigma_length_mm: float = Field(ge=0)
    sigma_angle_deg: float = Field(ge=0)
    axis_misalignment_deg: float = 0.0
    tool_length_error_mm: float = 0.0
    gain_error_ppm: float = 0.0
    face_offset_mm: float = Field(ge=0)
    face_tilt_deg: float = Field(ge=0)


class Effects(BaseModel):
    """``effects:``: the arm's and the indicator's non-geometric effects."""

    model_config = ConfigDict(extra="forbid")
    repeatability_deg: float = Field(ge=0)
    compliance: bool
    joint_stiffness_Nm_rad: list[float] = Field(min_length=6, max_length=6)
    noise_mm: float = Field(ge=0)
    resolution_mm: float = Field(ge=0)
    outlier_rate: float = Field(ge=0, le=1)
    outlier_mm: float = Field(ge=0)
    drift_mm_per_h: float = 0.0


class Physics(BaseModel):
    """``physics:``: the model's time step and ASSUMED masses and rotor inertias."""

    model_config = ConfigDict(extra="forbid")
    timestep_s: float = Field(gt=0, le=0.002)
    link_mass_kg: list[float] = Field(default=list(LINK_MASS_KG), min_length=6, max_length=6)
    armature_kgm2: list[float] = Field(default=list(ARMATURE), min_length=6, max_length=6)
    mass_error_rel: float = Field(default=0.10, ge=0, le=0.5)
    """Relative sigma of the TRUE link masses about the robot file's nominal ones (drawn
    per link with the seed by :func:`sim.truth.draw_truth`): the fit never sees them."""


class _Profile(BaseModel):
    """The file: a name, the seed of the truth draw and the three sections."""

    model_config = ConfigDict(extra="forbid")
    name: str
    seed: int = 0
    errors: Errors
    effects: Effects
    physics: Physics


@dataclass(frozen=True)
class TwinProfile:
    """A loaded twin profile (the YAML's units: mm, deg)."""

    name: str
    seed: int
    errors: Errors
    effects: Effects
    physics: Physics
    text: str


def load_profile(path: str | Path) -> TwinProfile:
    """Load ``configs/twins/<name>.yaml``."""
    data = load_yaml_mapping(path, "twin profile")
    p: _Profile = validate(_Profile, data, path)
    return TwinProfile(p.name, p.seed, p.errors, p.effects, p.physics, Path(path).read_text())
