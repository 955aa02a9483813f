"""What the deploy side knows about the vehicle: a small snapshot filled from its telemetry.

Filled by the link's receive thread from HEARTBEAT, ATTITUDE, LOCAL_POSITION_NED and SYS_STATUS;
read by the policy loop as an immutable copy (``VehicleLink.state``). Times are the companion
computer's ``time.monotonic()`` at reception; ``None`` means "never received".
"""

from __future__ import annotations

from dataclasses import dataclass, replace


@dataclass(frozen=True)
class Telemetry:
    mode: str | None = None
    armed: bool = False
    custom_mode: int | None = None
    system_status: int | None = None
    heartbeat_at: float | None = None
    # ATTITUDE (rad, rad/s)
    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0
    yaw_rate: float = 0.0
    attitude_at: float | None = None
    # LOCAL_POSITION_NED (m, m/s)
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    position_at: float | None = None
    # SYS_STATUS
    battery_voltage: float | None = None  # V
    battery_remaining: int | None = None  # %
    status_at: float | None = None

    @property
    def ground_speed(self) -> float:
        return float((self.velocity[0] ** 2 + self.velocity[1] ** 2) ** 0.5)

    def updated(self, msg, now: float, modes_by_number: dict[int, str] | None) -> Telemetry:
        """This snapshot with one message applied (messages of other kinds leave it unchanged)."""
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            mode = (modes_by_number or {}).get(msg.custom_mode, f"MODE({msg.custom_mode})")
            return replace(
                self,
                mode=mode,
                custom_mode=msg.custom_mode,
                system_status=msg.system_status,
                armed=bool(msg.base_mode & 128),
                heartbeat_at=now,
            )  # MAV_MODE_FLAG_SAFETY_ARMED
        if kind == "ATTITUDE":
            return replace(self, roll=msg.roll, pitch=msg.pitch, yaw=msg.yaw, yaw_rate=msg.yawspeed, attitude_at=now)
        if kind == "LOCAL_POSITION_NED":
            return replace(self, position=(msg.x, msg.y, msg.z), velocity=(msg.vx, msg.vy, msg.vz), position_at=now)
        if kind == "SYS_STATUS":
            return replace(
                self,
                battery_voltage=msg.voltage_battery / 1000.0,
                battery_remaining=msg.battery_remaining,
                status_at=now,
            )
        return self
