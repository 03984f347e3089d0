"""The selectable slip laws by name (the node's ``controller_type`` parameter)."""

from __future__ import annotations

from abs_controller.baselines import (DEFAULT_HYSTERESIS_SLIP, BangBangSlipLaw, PidGains,
                                      PidSlipLaw)
from abs_controller.command_stage import BrakeCommandStage, PairingSettings
from abs_controller.dafc import DafcGains, DafcSlipLaw
from abs_controller.slip_control import (ActuatorLimits, GuardSettings, SlipController, SlipLaw,
                                         VehicleConstants)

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


def build_command_stage(values: dict) -> BrakeCommandStage:
    """The controller node's core object from its parameter values (names as in
    controller_node.PARAMETERS; ValueError on bad ones).  The node and the one-process loop of
    the benchmarks both build it here."""
    vehicle = VehicleConstants(values["wheel_radius_m"], values["brake_gain_nm_per_bar"],
                               values["wheel_inertia_kg_m2"])
    limits = ActuatorLimits(values["pressure_rate_max_bar_s"], values["pressure_max_bar"])
    dafc = DafcGains(**{name[5:]: (tuple(value) if isinstance(value, (list, tuple)) else value)
                        for name, value in values.items() if name.startswith("dafc.")})
    pid = PidGains(**{name[4:]: value for name, value in values.items()
                      if name.startswith("pid.")})
    law = make_slip_law(values["controller_type"], vehicle, limits, dafc_gains=dafc,
                        pid_gains=pid, hysteresis_slip=values["bang_bang.hysteresis_slip"])
    guard = GuardSettings(values["fallback_slip_ratio"], values["min_control_speed_m_s"],
                          values["max_step_s"], values["max_vehicle_speed_m_s"])
    pairing = PairingSettings(values["lockstep"], values["reference_wait_s"],
                              values["reference_max_age_s"])
    return BrakeCommandStage(SlipController(law, guard), vehicle.wheel_radius_m, pairing)
