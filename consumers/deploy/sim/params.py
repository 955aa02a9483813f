"""Simulated-vehicle parameters from a TOML file (``copter.toml`` and ``car.toml`` are the defaults).

Every key is checked; an error is one line naming the file and the key path
(``my.toml: loiter.speed: Input should be greater than 0``).
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

HERE = Path(__file__).resolve().parent
DEFAULTS = {"copter": HERE / "copter.toml", "car": HERE / "car.toml"}


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class VehicleSection(_Strict):
    kind: Literal["copter", "car"]
    physics_hz: float = Field(200.0, gt=0)
    telemetry_hz: float = Field(10.0, gt=0, le=100)
    home: tuple[float, float, float] = (38.9897, -76.9378, 20.0)


class LoiterSection(_Strict):
    speed: float = Field(5.0, gt=0)
    accel_max: float = Field(5.0, gt=0)
    velocity_gain: float = Field(2.0, gt=0)
    position_gain: float = Field(1.0, ge=0)
    angle_max: float = Field(30.0, gt=0, lt=80)
    attitude_tau: float = Field(0.12, gt=0)
    drag: float = Field(0.25, ge=0)
    climb_up: float = Field(2.5, gt=0)
    climb_down: float = Field(1.5, gt=0)
    accel_z: float = Field(2.5, gt=0)
    yaw_rate: float = Field(90.0, gt=0)
    land_speed: float = Field(0.5, gt=0)


class DriveSection(_Strict):
    cruise_speed: float = Field(1.0, gt=0)
    turn_rate: float = Field(120.0, gt=0)
    track: float = Field(0.058, gt=0)
    wheel_speed_max: float = Field(1.2, gt=0)
    accel_max: float = Field(2.0, gt=0)
    speed_tau: float = Field(0.1, gt=0)


class RcSection(_Strict):
    pwm_min: int = Field(1100, ge=800, le=1500)  # RCn_MIN, RCn_TRIM, RCn_MAX of every channel
    pwm_trim: int = Field(1500, ge=900, le=2100)
    pwm_max: int = Field(1900, ge=1500, le=2200)
    override_time: float = Field(3.0, gt=0)
    deadzone: int = Field(20, ge=0, le=200)
    throttle_deadzone: int = Field(100, ge=0, le=300)
    sysid_mygcs: int = Field(255, ge=1, le=255)


class DisturbanceSection(_Strict):
    gust_sigma: float = Field(0.0, ge=0)


class SimParams(_Strict):
    vehicle: VehicleSection
    loiter: LoiterSection = LoiterSection()
    drive: DriveSection = DriveSection()
    rc: RcSection = RcSection()
    disturbance: DisturbanceSection = DisturbanceSection()


class ParamsError(ValueError):
    """A parameter file that cannot be used; the message is one line naming file and key."""


def load_params(source: str | Path) -> SimParams:
    """Parameters from a TOML file, or the shipped defaults for ``"copter"`` / ``"car"``."""
    path = DEFAULTS.get(str(source), Path(source))
    try:
        data = tomllib.loads(path.read_text())
    except OSError as e:
        raise ParamsError(f"{path}: cannot read: {e.strerror}") from None
    except tomllib.TOMLDecodeError as e:
        raise ParamsError(f"{path}: invalid TOML: {e}") from None
    try:
        return SimParams.model_validate(data)
    except ValidationError as e:
        err = e.errors()[0]
        key = ".".join(str(p) for p in err["loc"])
        raise ParamsError(f"{path}: {key}: {err['msg']}, got {err.get('input')!r}") from None
