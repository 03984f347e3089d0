"""The selectable slip laws by name (the node's ``controller_type`` parameter)."""

from __future__ import annotations

from abs_controller.baselines import (DEFAULT_HYSTERESIS_SLIP, BangBangSlipLaw, PidGains,
                                      PidSlipLaw)
from abs_controller.dafc import DafcGains, DafcSlipLaw
from abs_controller.slip_control import ActuatorLimits, SlipLaw, VehicleConstants

#: Values of ``controller_type``; the first is the default.
CONTROLLER_TYPES = ("dafc", "bang_bang", "pid")


def make_slip_law(controller_type: str, vehicle: VehicleConstants, limits: ActuatorLimits,
                  dafc_gains: DafcGains | None = None, pid_gains: PidGains | None = None,
                  hysteresis_slip: float = DEFAULT_HYSTERESIS_SLIP) -> SlipLaw:
    """The law named ``controller_type`` (one of CONTROLLER_TYPES); ValueError otherwise."""
    if controller_type == "dafc":
        return DafcSlipLaw(vehicle=vehicle, limits=limits, gains=dafc_gains)
    if controller_type == "bang_bang":
        return BangBangSlipLaw(limits=limits, hysteresis_slip=hysteresis_slip)
    if controller_type == "pid":
        return PidSlipLaw(vehicle=vehicle, limits=limits, gains=pid_gains)
    raise ValueError(f"controller_type must be one of {', '.join(CONTROLLER_TYPES)}, got "
                     f"{controller_type!r}")
