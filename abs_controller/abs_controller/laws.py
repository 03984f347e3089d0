"""The selectable slip laws by name (the node's ``controller_type`` parameter)."""

from __future__ import annotations

from dataclasses import replace
from typing import Callable

from abs_controller.baselines import BangBangSlipLaw, PidGains, PidSlipLaw, checked_hysteresis
from abs_controller.command_stage import BrakeCommandStage, PairingSettings
from abs_controller.dafc import DafcGains, DafcSlipLaw
from abs_controller.identification import VehicleBounds
from abs_controller.slip_control import (ActuatorLimits, GuardSettings, SlipController, SlipLaw,
                                         VehicleConstants)

#: Values of ``controller_type``; the first is the default.
CONTROLLER_TYPES = ("dafc", "bang_bang", "pid")


def make_slip_law(controller_type: str, vehicle: VehicleConstants, limits: ActuatorLimits,
                  gains, bounds: VehicleBounds | None = None) -> SlipLaw:
    """The law named ``controller_type`` (one of CONTROLLER_TYPES) with its ``gains``
    (:func:`law_gains`); ValueError for another name.  The self-tuning DAFC takes ``vehicle``
    as its starting point within ``bounds``; the PID uses ``vehicle`` as told (frozen).
    """
    if controller_type == "dafc":
        return DafcSlipLaw(vehicle=vehicle, limits=limits, gains=gains, bounds=bounds)
    if controller_type == "bang_bang":
        return BangBangSlipLaw(limits=limits, hysteresis_slip=gains)
    if controller_type == "pid":
        return PidSlipLaw(vehicle=vehicle, limits=limits, gains=gains)
    raise ValueError(f"controller_type must be one of {', '.join(CONTROLLER_TYPES)}, got "
                     f"{controller_type!r}")


def law_gains(controller_type: str, values: dict):
    """The gains of the law ``controller_type`` from the node's parameter values (names as in
    controller_node.PARAMETERS): DafcGains, PidGains or the bang-bang hysteresis (slip);
    ValueError on a bad one.
    """
    if controller_type == "dafc":
        return DafcGains(**{name[5:]: (tuple(value) if isinstance(value, (list, tuple))
                                       else value)
                            for name, value in values.items() if name.startswith("dafc.")})
    if controller_type == "pid":
        return PidGains(**{name[4:]: value for name, value in values.items()
                           if name.startswith("pid.")})
    if controller_type == "bang_bang":
        return checked_hysteresis(values["bang_bang.hysteresis_slip"])
    raise ValueError(f"controller_type must be one of {', '.join(CONTROLLER_TYPES)}, got "
                     f"{controller_type!r}")


def build_command_stage(values: dict) -> BrakeCommandStage:
    """The controller node's core object from its parameter values (names as in
    controller_node.PARAMETERS; ValueError on bad ones).  The node and the one-process loop of
    the benchmarks both build it here.  ``expected_speed_estimate_publishers`` > 0 makes the
    lockstep pairing wait for the speed_estimate of each stamp too; ``speed_source`` picks the
    vehicle speed (abs_controller.command_stage).
    """
    vehicle = VehicleConstants(values["wheel_radius_m"], values["brake_gain_nm_per_bar"],
                               values["wheel_inertia_kg_m2"])
    limits = ActuatorLimits(values["pressure_rate_max_bar_s"], values["pressure_max_bar"])
    bounds = VehicleBounds(values["wheel_inertia_min_kg_m2"], values["wheel_inertia_max_kg_m2"],
                           values["brake_gain_min_nm_per_bar"], values["brake_gain_max_nm_per_bar"],
                           values["brake_lag_max_s"], values["brake_delay_max_s"])
    law = make_slip_law(values["controller_type"], vehicle, limits,
                        law_gains(values["controller_type"], values), bounds)
    guard = GuardSettings(values["fallback_slip_ratio"], values["min_control_speed_m_s"],
                          values["max_step_s"], values["max_vehicle_speed_m_s"])
    speed_estimate_expected = values["expected_speed_estimate_publishers"] > 0
    if values["speed_source"] == "estimated" and not speed_estimate_expected:
        raise ValueError("speed_source 'estimated' needs expected_speed_estimate_publishers > 0 "
                         "(without it the node does not read speed_estimate and would never "
                         "brake)")
    pairing = PairingSettings(values["lockstep"], values["reference_wait_s"],
                              values["reference_max_age_s"],
                              speed_estimate_expected=speed_estimate_expected)
    return BrakeCommandStage(SlipController(law, guard), vehicle.wheel_radius_m, pairing,
                             values["speed_source"], values["extrapolate_held_wheel_speed"],
                             values["held_wheel_speed_slope_window_s"],
                             values["held_wheel_speed_noise_sigmas"],
                             values["held_wheel_speed_extrapolation_max_s"],
                             values["encoder_teeth"],
                             values["noisy_wheel_speed_loss_per_tooth_max"])


def retune_command_stage(stage: BrakeCommandStage, values: dict) -> Callable[[], None]:
    """Check new values for a running stage and return the function that applies them.

    Takes effect from the next command: the gains of the law the stage runs (its
    ``controller_type``'s) and ``fallback_slip_ratio``; the law's state carries over (each
    law's ``retune``).  ValueError names a bad value; nothing changes then.
    """
    gains = law_gains(values["controller_type"], values)
    controller = stage.controller
    guard = replace(controller.settings, fallback_slip_ratio=values["fallback_slip_ratio"])

    def apply() -> None:
        controller.law.retune(gains)
        controller.settings = guard

    return apply
