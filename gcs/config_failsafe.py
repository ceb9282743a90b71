"""``[gcs.failsafe]``: what every vehicle must do on its own when the GCS is gone (checked before take-off).

Kept apart from :mod:`gcs.onboard.limits`, which does the checking over MAVLink, so loading a config
needs nothing but pydantic.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

if TYPE_CHECKING:
    from gcs.onboard.failsafe_params import Policy

Action = Literal["hold", "land", "rtl"]


class FailsafeConfig(BaseModel):
    """``[gcs.failsafe]``: what every vehicle must do on its own, checked (or set) before take-off.

    The default is a careful operator's: GCS lost for 10 s -> land; offboard setpoints lost for 1 s ->
    hold (so a restarted GCS can ``--resume`` within the 10 s); fence breached -> hold.
    """

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)

    on_gcs_loss: Action = Field("land", description="PX4 NAV_DLL_ACT / ArduPilot FS_GCS_ENABLE")
    gcs_loss_timeout_s: float = Field(
        10.0, ge=1.0, le=3600.0, description="PX4 COM_DL_LOSS_T / ArduPilot FS_GCS_TIMEOUT (vehicle s)"
    )
    on_offboard_loss: Action = Field("hold", description="PX4 COM_OBL_RC_ACT (ArduPilot holds by itself)")
    offboard_loss_timeout_s: float = Field(
        1.0, gt=0.0, le=600.0, description="PX4 COM_OF_LOSS_T / ArduPilot GUID_TIMEOUT (vehicle s)"
    )
    on_fence_breach: Action = Field("hold", description="PX4 GF_ACTION / ArduPilot FENCE_ACTION")
    on_low_battery: Action = Field(
        "land",
        description="the autopilot's own backstop below the GCS's planned "
        "returns: PX4 COM_LOW_BAT_ACT / ArduPilot BATT_FS_LOW_ACT (3.5: FS_BATT_ENABLE); "
        "hold = warn only",
    )
    low_battery: float = Field(
        0.15,
        gt=0,
        lt=1,
        description="PX4 BAT_LOW_THR / ArduPilot BATT_LOW_MAH as a "
        "fraction of BATT_CAPACITY; keep it under [gcs] battery_reserve",
    )
    critical_battery: float = Field(
        0.07,
        gt=0,
        lt=1,
        description="PX4 BAT_CRIT_THR / ArduPilot BATT_CRT_MAH (fraction): the autopilot lands",
    )
    low_cell_volts: float = Field(
        3.5,
        ge=2.5,
        le=4.4,
        description="ArduPilot BATT_LOW_VOLT (3.5: FS_BATT_VOLTAGE) "
        "a cell, times the cells counted from the voltage it reports on the ground; 3.5 V "
        "(ArduCopter's 10.5 V on 3S) fires below battery_reserve even under a hover's sag "
        "(a LiPo; Li-ion packs want less)",
    )
    critical_cell_volts: float = Field(
        3.4, ge=2.5, le=4.4, description="ArduPilot BATT_CRT_VOLT a cell (below low_cell_volts)"
    )
    ceiling_margin_m: float = Field(
        0.0,
        ge=0.0,
        le=1000.0,
        description="the vehicles' own ceiling (GF_MAX_VER_DIST / FENCE_ALT_MAX) is [gcs] ceiling_m plus this: a "
        "backstop above the GCS's operational ceiling, so that an overshoot the GCS brings back itself "
        "does not trip the vehicle's fence action",
    )
    on_mismatch: Literal["refuse", "fix"] = Field(
        "refuse", description="a differing parameter: refuse to fly (with a table) or set it and read it back"
    )
    fence: Literal["required", "best_effort", "off"] = Field(
        "required", description="upload the fence; a vehicle that refuses it does not fly unless best_effort"
    )
    firmware_limits: Literal["refuse", "accept"] = Field(
        "refuse",
        description="where a vehicle's firmware cannot do what this policy asks (ArduCopter before "
        "4.1: no FS_GCS_TIMEOUT, a fixed 5 s; no GUID_TIMEOUT, position targets held; 3.5: RTL, not land, on GCS "
        "loss), fly with its built-in behaviour as the pre-flight table states it, or refuse",
    )

    @model_validator(mode="after")
    def _ordered(self) -> FailsafeConfig:
        if self.critical_cell_volts >= self.low_cell_volts:  # ArduPilot refuses to arm with them inverted
            raise ValueError(
                f"critical_cell_volts ({self.critical_cell_volts}) must be below low_cell_volts "
                f"({self.low_cell_volts})"
            )
        return self

    def policy(self) -> Policy:
        from gcs.onboard.failsafe_params import Policy  # the MAVLink side, only when flying

        return Policy(
            on_gcs_loss=self.on_gcs_loss,
            gcs_loss_timeout_s=self.gcs_loss_timeout_s,
            on_offboard_loss=self.on_offboard_loss,
            offboard_loss_timeout_s=self.offboard_loss_timeout_s,
            on_fence_breach=self.on_fence_breach,
            on_low_battery=self.on_low_battery,
            low_battery=self.low_battery,
            critical_battery=self.critical_battery,
            low_cell_volts=self.low_cell_volts,
            critical_cell_volts=self.critical_cell_volts,
        )
