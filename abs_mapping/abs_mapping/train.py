"""Train the mapping net on the plant's optimal-slip surface; the ``train_mapping`` command.

The training set is the peak locus of the lumped steady state (the plant's own model, docs/design.md
§3) sampled on a grid log-spaced in theta and in v (abs_mapping.surface.peak_locus_samples): exact
(theta, omega) -> lambda* pairs.  A 2 -> 16 -> 16 -> 1 tanh net is fitted by full-batch Adam on the
mean squared slip error.  Everything is seeded, so retraining on the same machine gives the same
weights bit for bit; ``train_mapping --check`` and tests/test_mapping_net.py compare the shipped
file with a fresh retraining.

Usage::

    train_mapping [--out PATH] [--param NAME=VALUE ...]   # write the weights file
    train_mapping --check [--out PATH] [--param ...]      # exit 1 unless PATH matches retraining

``--out`` defaults to the file shipped in the package; ``--param`` overrides a plant parameter
by its VehicleParameters.as_dict() name (e.g. ``tire.mu_static=1.5``) for a stack whose plant
differs from the pinned defaults (only the tyre and the wheel radius change the surface).

No ROS import.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time
from dataclasses import asdict, dataclass, field

# Single-threaded BLAS when this is the first module to load numpy (the train_mapping command):
# the (2501 x 16) products gain nothing from threads, and on a busy machine OpenBLAS threads
# waiting on each other made training three times slower (measured: 2.6 vs 0.9 ms a step).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

from abs_mapping.mapping_net import (SlipMap, WeightsFileError, plant_parameters_hash,
                                     retrain_hint, shipped_weights_path, surface_parameters)
from abs_mapping.mlp import fit_least_squares, initial_weights
from abs_mapping.surface import SurfaceDomain, peak_locus_samples, wheel_speed_range
from abs_plant.quarter_car import VehicleParameters

#: Bump when the training algorithm changes in a way the configuration does not capture.
TRAINING_CODE_VERSION = 1

#: Retraining must reproduce the shipped slip references to this.  They agree bit for bit on one
#: machine, not across CPUs: the surface's golden-section search branches on mu's last bits and
#: Adam amplifies that over 16000 steps (another CPU or BLAS kernel differs by a few 1e-6).  The
#: configuration hash catches every change of TrainingConfig; this catches the code drifting
#: under it, which moves the references far more (1000 Adam steps fewer: 2.1e-4, another seed:
#: 1.3e-3).
REPRODUCTION_TOLERANCE_SLIP = 2e-5


@dataclass(frozen=True)
class TrainingConfig:
    """Everything that decides the trained weights (hashed into the weights file).

    Attributes:
        domain: the (theta, v) box of the surface.
        hidden_sizes: widths of the two tanh layers.
        seed: seed of the initial weights.
        theta_count, speed_count: training grid (log-spaced in theta and in v).
        iterations: full-batch Adam steps.
        peak_learning_rate, final_learning_rate: ends of the cosine-annealed step size.
        omega_offset_rad_s: omega_0 of the input feature log(1 + omega/omega_0), rad/s.
        edge_table_size: theta points of the tabulated locus edges used for clamping.
    """

    domain: SurfaceDomain = field(default_factory=SurfaceDomain)
    hidden_sizes: tuple = (16, 16)
    seed: int = 5
    theta_count: int = 41
    speed_count: int = 61
    iterations: int = 16000
    peak_learning_rate: float = 0.01
    final_learning_rate: float = 1e-5
    omega_offset_rad_s: float = 2.0
    edge_table_size: int = 241

    def as_dict(self) -> dict:
        record = asdict(self)
        record["hidden_sizes"] = list(self.hidden_sizes)
        return record


def training_config_hash(config: TrainingConfig) -> str:
    """SHA-256 of the configuration together with TRAINING_CODE_VERSION."""
    record = {"config": config.as_dict(), "training_code_version": TRAINING_CODE_VERSION}
    return hashlib.sha256(json.dumps(record, sort_keys=True).encode()).hexdigest()


def train_slip_map(params: VehicleParameters, config: TrainingConfig) -> SlipMap:
    """Fit the net to lambda*(theta, omega) of the lumped model and return the SlipMap."""
    domain = config.domain
    samples = peak_locus_samples(params, domain, config.theta_count, config.speed_count)
    edge_thetas = np.geomspace(domain.theta_min, domain.theta_max, config.edge_table_size)
    edge_low, edge_high = wheel_speed_range(edge_thetas, params, domain)
    slip_low, slip_high = samples.slip_ratio.min(), samples.slip_ratio.max()
    net = initial_weights((2,) + tuple(config.hidden_sizes) + (1,), config.seed)
    slip_map = SlipMap(net, domain, omega_offset_rad_s=config.omega_offset_rad_s,
                       omega_top_rad_s=float(edge_high.max()),
                       slip_centre=0.5 * (slip_high + slip_low),
                       slip_half_range=0.5 * (slip_high - slip_low),
                       edge_omega_low_rad_s=edge_low, edge_omega_high_rad_s=edge_high,
                       metadata={})
    inputs = slip_map.features(samples.theta, samples.omega_rad_s)
    targets = ((samples.slip_ratio - slip_map.slip_centre) / slip_map.slip_half_range)[:, None]
    losses = fit_least_squares(net, inputs, targets, config.iterations,
                               config.peak_learning_rate, config.final_learning_rate)
    residual = (slip_map.reference_slip_ratios(samples.theta, samples.omega_rad_s)
                - samples.slip_ratio)
    slip_map.metadata = {
        "description": "lambda_d = M(theta, omega): optimal slip on the peak locus of the "
                       "lumped LuGre steady state (abs_mapping.surface)",
        "plant_parameters_hash": plant_parameters_hash(params),
        "plant_parameters": surface_parameters(params),
        "training_config": config.as_dict(),
        "training_config_hash": training_config_hash(config),
        "training_code_version": TRAINING_CODE_VERSION,
        "final_loss_normalised_mse": float(losses[-1]),
        "training_rms_slip_error": float(np.sqrt(np.mean(residual ** 2))),
        "training_max_slip_error": float(np.max(np.abs(residual))),
        "training_samples": int(samples.theta.size),
    }
    return slip_map


def reproduction_error(shipped: SlipMap, retrained: SlipMap) -> float:
    """Largest |lambda_shipped - lambda_retrained| over a grid of the domain (and the edges)."""
    if shipped.domain != retrained.domain or (shipped.edge_omega_low_rad_s.shape
                                              != retrained.edge_omega_low_rad_s.shape):
        return float("inf")
    domain = retrained.domain
    thetas = np.geomspace(domain.theta_min, domain.theta_max, 57)[:, None]
    omegas = np.linspace(0.0, retrained.omega_top_rad_s, 83)[None, :]
    slips = np.abs(shipped.reference_slip_ratios(thetas, omegas)
                   - retrained.reference_slip_ratios(thetas, omegas))
    return float(np.max(slips))


def mismatch_with_retraining(path, params: VehicleParameters, config: TrainingConfig):
    """Why the weights file at ``path`` differs from a fresh retraining (None if it does not).

    A file made with another configuration is reported without retraining (it cannot match).

    Raises:
        WeightsFileError: the file is missing, corrupt or for other plant parameters.
    """
    shipped = SlipMap.load(path, params)
    if shipped.metadata.get("training_config_hash") != training_config_hash(config):
        return "it was trained with another training configuration or code version"
    error = reproduction_error(shipped, train_slip_map(params, config))
    if not error <= REPRODUCTION_TOLERANCE_SLIP:
        return (f"retraining changes the slip reference by up to {error:.3g} "
                f"(tolerance {REPRODUCTION_TOLERANCE_SLIP:g})")
    return None


def vehicle_parameters_with(assignments) -> VehicleParameters:
    """VehicleParameters with ``NAME=VALUE`` overrides (names as in as_dict(), values floats)."""
    known = VehicleParameters().as_dict()
    overrides = {}
    for assignment in assignments:
        name, separator, value = assignment.partition("=")
        if not separator or name not in known:
            raise ValueError(f"--param {assignment!r}: expected NAME=VALUE with NAME one of "
                             f"{', '.join(known)}")
        try:
            overrides[name] = float(value)
        except ValueError:
            raise ValueError(f"--param {assignment!r}: {value!r} is not a number") from None
    return VehicleParameters().with_overrides(**overrides)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="train_mapping",
        description="Train the optimal-slip mapping net on the plant's lumped steady state.")
    parser.add_argument("--out", default=str(shipped_weights_path()),
                        help="weights file to write (with --check: to compare); default: the "
                             "file shipped in the abs_mapping package (%(default)s)")
    parser.add_argument("--check", action="store_true",
                        help="do not write: exit 1 unless --out matches a fresh retraining")
    parser.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                        help="plant parameter override, e.g. tire.mu_static=1.5 (repeatable)")
    args = parser.parse_args(argv)
    try:
        params = vehicle_parameters_with(args.param)
    except ValueError as error:
        parser.error(str(error))
    config = TrainingConfig()
    if args.check:
        try:
            mismatch = mismatch_with_retraining(args.out, params, config)
        except WeightsFileError as error:
            print(f"train_mapping: {error}", file=sys.stderr)
            return 1
        if mismatch:
            print(f"train_mapping: {args.out} is out of date: {mismatch}. "
                  + retrain_hint(args.out, params), file=sys.stderr)
            return 1
        print(f"train_mapping: {args.out} matches retraining")
        return 0
    start = time.perf_counter()
    try:
        slip_map = train_slip_map(params, config)
    except ValueError as error:  # e.g. a tyre whose peak locus is not monotone in v
        print(f"train_mapping: cannot train for these plant parameters: {error}", file=sys.stderr)
        return 1
    elapsed = time.perf_counter() - start
    slip_map.save(args.out)
    meta = slip_map.metadata
    print(f"train_mapping: wrote {args.out} in {elapsed:.1f} s: {meta['training_samples']} "
          f"samples, final normalised MSE {meta['final_loss_normalised_mse']:.3g}, training RMS "
          f"slip error {meta['training_rms_slip_error']:.2e}, max "
          f"{meta['training_max_slip_error']:.2e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
