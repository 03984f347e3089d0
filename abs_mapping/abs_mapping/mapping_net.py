"""The trained mapping lambda_d = M(theta, omega): normalisation, clamping, weights file
(docs/design.md §3).

A :class:`SlipMap` is the trained network plus everything needed to use it outside training:

- inputs: u0 = log(theta) scaled to [-1, 1] over the domain; u1 = log(1 + omega/omega_offset)
  scaled to [-1, 1] over [0, omega_top] (the log spreads the steep low-speed part of the
  surface over more of the input range);
- output: lambda = slip_centre + slip_half_range * y, so the net works on a target of order 1;
- the domain: theta is clamped to [theta_min, theta_max], omega to the locus wheel speeds
  [omega_low(theta), omega_high(theta)] at the domain's bottom and top vehicle speeds
  (tabulated on a uniform log-theta grid, interpolated linearly), exactly as the training
  surface is clamped (abs_mapping.surface).

The weights file is an ``.npz`` with the arrays and one JSON metadata string (input domain,
normalisation, final loss, training configuration and its hash, and a hash of the plant
parameters the surface depends on).  It loads without pickle.  A missing, corrupt or mismatched
file raises :class:`WeightsFileError`, whose message says how to retrain.

No ROS import.
"""

from __future__ import annotations

import hashlib
import json
import math
import zipfile
from collections import namedtuple
from importlib import resources
from pathlib import Path

import numpy as np

from abs_mapping.mlp import NetworkWeights, TwoInputEvaluator, forward
from abs_mapping.surface import SurfaceDomain
from abs_plant.quarter_car import VehicleParameters

#: Version of the file layout below; bump when it changes (old files are then refused).
WEIGHTS_FILE_FORMAT = 1


def shipped_weights_path() -> Path:
    """The weights file shipped inside the Python package (source tree and install alike)."""
    return Path(str(resources.files("abs_mapping") / "data" / "mapping_net.npz"))


def surface_parameters(params: VehicleParameters) -> dict[str, float]:
    """The parameters the surface lambda*(theta, omega) depends on, by their as_dict() names.

    These are the tyre parameters (the steady-state friction) and the wheel radius (omega =
    (1 - lambda)*v/R); mass, inertia, brake gain and actuator limits do not enter it.
    """
    return {key: value for key, value in params.as_dict().items()
            if key.startswith("tire.") or key == "wheel_radius_m"}


def retrain_hint(path, params: VehicleParameters | None = None) -> str:
    """How to write a weights file for ``params`` at ``path`` (the command line to run)."""
    defaults = surface_parameters(VehicleParameters())
    overrides = "".join(f" --param {key}={value!r}"
                        for key, value in surface_parameters(params or VehicleParameters()).items()
                        if value != defaults[key])
    return (f"Retrain it with `train_mapping --out {path}{overrides}` (from the source tree: "
            f"`python3 -m abs_mapping.train --out {path}{overrides}`).")


class WeightsFileError(RuntimeError):
    """The weights file is missing, corrupt or does not fit the current plant parameters."""


def plant_parameters_hash(params: VehicleParameters) -> str:
    """SHA-256 of :func:`surface_parameters` (sorted JSON)."""
    text = json.dumps(surface_parameters(params), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


#: One evaluation: the slip reference and which inputs had to be clamped into the domain.
MappedSlip = namedtuple("MappedSlip", ["slip_ratio", "theta_clamped", "omega_clamped"])


class SlipMap:
    """The trained optimal-slip map with its input domain and normalisation.

    Args:
        net: 2 -> h -> h -> 1 network weights.
        domain: the (theta, v) box it was trained on.
        omega_offset_rad_s: omega_0 of the input feature log(1 + omega/omega_0), rad/s.
        omega_top_rad_s: largest locus wheel speed of the domain (feature scale), rad/s.
        slip_centre, slip_half_range: output scaling, lambda = centre + half_range * y.
        edge_omega_low_rad_s, edge_omega_high_rad_s: locus wheel speeds at the domain's bottom
            and top vehicle speeds on ``len(...)`` theta points log-spaced over the domain.
        metadata: JSON-serialisable dict written to the file (training record, hashes).
    """

    _ARRAYS = ("weights_0", "weights_1", "weights_2", "biases_0", "biases_1", "biases_2",
               "edge_omega_low_rad_s", "edge_omega_high_rad_s")

    def __init__(self, net: NetworkWeights, domain: SurfaceDomain, omega_offset_rad_s: float,
                 omega_top_rad_s: float, slip_centre: float, slip_half_range: float,
                 edge_omega_low_rad_s, edge_omega_high_rad_s, metadata: dict):
        self.net = net
        self.domain = domain
        self.omega_offset_rad_s = float(omega_offset_rad_s)
        self.omega_top_rad_s = float(omega_top_rad_s)
        self.slip_centre = float(slip_centre)
        self.slip_half_range = float(slip_half_range)
        self.edge_omega_low_rad_s = np.asarray(edge_omega_low_rad_s, dtype=float)
        self.edge_omega_high_rad_s = np.asarray(edge_omega_high_rad_s, dtype=float)
        self.metadata = metadata
        self._log_theta_min = math.log(domain.theta_min)
        self._log_theta_span = math.log(domain.theta_max) - self._log_theta_min
        self._log_omega_span = math.log1p(self.omega_top_rad_s / self.omega_offset_rad_s)
        self._edge_step = self._log_theta_span / (self.edge_omega_low_rad_s.size - 1)
        self._edge_low = self.edge_omega_low_rad_s.tolist()
        self._edge_high = self.edge_omega_high_rad_s.tolist()
        self._evaluate_net = TwoInputEvaluator(net)

    # --- batch path (training, tests, figures) ------------------------------------------------
    def features(self, theta, omega_rad_s) -> np.ndarray:
        """Normalised net inputs (n, 2) for in-domain theta and omega arrays (no clamping)."""
        theta = np.asarray(theta, dtype=float).ravel()
        omega = np.asarray(omega_rad_s, dtype=float).ravel()
        u0 = 2.0 * (np.log(theta) - self._log_theta_min) / self._log_theta_span - 1.0
        u1 = 2.0 * np.log1p(omega / self.omega_offset_rad_s) / self._log_omega_span - 1.0
        return np.stack([u0, u1], axis=1)

    def clamp(self, theta, omega_rad_s):
        """theta and omega arrays clamped into the domain (broadcast, flattened)."""
        theta_b, omega_b = np.broadcast_arrays(np.asarray(theta, float),
                                               np.asarray(omega_rad_s, float))
        theta = np.clip(theta_b.ravel(), self.domain.theta_min, self.domain.theta_max)
        position = (np.log(theta) - self._log_theta_min) / self._edge_step
        grid = np.arange(self.edge_omega_low_rad_s.size)
        low = np.interp(position, grid, self.edge_omega_low_rad_s)
        high = np.interp(position, grid, self.edge_omega_high_rad_s)
        return theta, np.clip(omega_b.ravel(), low, high)

    def reference_slip_ratios(self, theta, omega_rad_s) -> np.ndarray:
        """lambda_d for arrays of theta and omega (clamped into the domain), shape broadcast."""
        shape = np.broadcast_shapes(np.shape(theta), np.shape(omega_rad_s))
        theta_c, omega_c = self.clamp(theta, omega_rad_s)
        y = forward(self.net, self.features(theta_c, omega_c))[-1][:, 0]
        return (self.slip_centre + self.slip_half_range * y).reshape(shape)

    # --- single-sample path (the node, every control period) ----------------------------------
    def evaluate(self, theta: float, omega_rad_s: float) -> MappedSlip:
        """lambda_d for one (theta, omega), clamped into the domain; ~15 us a call.

        Raises:
            ValueError: theta or omega is NaN or infinite (the caller picks a fallback).
        """
        if not (math.isfinite(theta) and math.isfinite(omega_rad_s)):
            raise ValueError(f"non-finite mapping input theta={theta}, omega={omega_rad_s}")
        domain = self.domain
        theta_clamped = not domain.theta_min <= theta <= domain.theta_max
        theta = min(max(theta, domain.theta_min), domain.theta_max)
        log_theta = math.log(theta) - self._log_theta_min
        position = log_theta / self._edge_step
        index = min(int(position), len(self._edge_low) - 2)
        frac = position - index
        low = self._edge_low[index] + frac * (self._edge_low[index + 1] - self._edge_low[index])
        high = self._edge_high[index] + frac * (self._edge_high[index + 1] - self._edge_high[index])
        omega_clamped = not low <= omega_rad_s <= high
        omega = min(max(omega_rad_s, low), high)
        u0 = 2.0 * log_theta / self._log_theta_span - 1.0
        u1 = 2.0 * math.log1p(omega / self.omega_offset_rad_s) / self._log_omega_span - 1.0
        slip = self.slip_centre + self.slip_half_range * self._evaluate_net(u0, u1)
        return MappedSlip(slip, theta_clamped, omega_clamped)

    # --- file ------------------------------------------------------------------------------------
    def save(self, path) -> None:
        """Write the weights file (``.npz``, no pickle) with the metadata as a JSON string."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = {f"weights_{i}": w for i, w in enumerate(self.net.weights)}
        arrays.update({f"biases_{i}": b for i, b in enumerate(self.net.biases)})
        metadata = dict(self.metadata,
                        format=WEIGHTS_FILE_FORMAT,
                        layer_sizes=list(self.net.layer_sizes),
                        domain=self.domain.as_dict(),
                        normalisation={"omega_offset_rad_s": self.omega_offset_rad_s,
                                       "omega_top_rad_s": self.omega_top_rad_s,
                                       "slip_centre": self.slip_centre,
                                       "slip_half_range": self.slip_half_range})
        with path.open("wb") as stream:
            np.savez(stream, edge_omega_low_rad_s=self.edge_omega_low_rad_s,
                     edge_omega_high_rad_s=self.edge_omega_high_rad_s,
                     metadata=np.array(json.dumps(metadata, sort_keys=True)), **arrays)

    @classmethod
    def load(cls, path, params: VehicleParameters | None = None) -> "SlipMap":
        """Read and validate a weights file against the plant parameters ``params``.

        Raises:
            WeightsFileError: missing, unreadable, incomplete or non-finite file, another file
                format, or trained for other plant parameters; the message says how to retrain.
        """
        params = params or VehicleParameters()
        path = Path(path)
        hint = retrain_hint(path, params)
        if not path.is_file():
            raise WeightsFileError(f"mapping weights file {path} not found. {hint}")
        try:
            with np.load(path, allow_pickle=False) as stored:
                arrays = {name: np.array(stored[name], dtype=float) for name in cls._ARRAYS}
                metadata = json.loads(str(stored["metadata"]))
            domain = SurfaceDomain(**metadata["domain"])
            scaling = metadata["normalisation"]
            file_format = metadata["format"]
            trained_hash = metadata["plant_parameters_hash"]
            layer_sizes = tuple(metadata["layer_sizes"])
        except (OSError, ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile) as error:
            raise WeightsFileError(f"mapping weights file {path} is corrupt "
                                   f"({type(error).__name__}: {error}). {hint}") from error
        if file_format != WEIGHTS_FILE_FORMAT:
            raise WeightsFileError(f"mapping weights file {path} has format {file_format}, this "
                                   f"code reads format {WEIGHTS_FILE_FORMAT}. {hint}")
        current_hash = plant_parameters_hash(params)
        if trained_hash != current_hash:
            raise WeightsFileError(
                f"mapping weights file {path} was trained for other plant parameters (hash "
                f"{trained_hash[:12]}, current {current_hash[:12]}). {hint}")
        net = NetworkWeights(weights=[arrays[f"weights_{i}"] for i in range(3)],
                             biases=[arrays[f"biases_{i}"] for i in range(3)])
        shapes_ok = (len(layer_sizes) == 4
                     and all(w.shape == (a, b) for w, a, b in
                             zip(net.weights, layer_sizes[:-1], layer_sizes[1:]))
                     and all(b.shape == (n,) for b, n in zip(net.biases, layer_sizes[1:]))
                     and arrays["edge_omega_low_rad_s"].ndim == 1
                     and (arrays["edge_omega_low_rad_s"].shape
                          == arrays["edge_omega_high_rad_s"].shape)
                     and arrays["edge_omega_low_rad_s"].size >= 2)
        values = list(arrays.values()) + [np.array(list(scaling.values()), dtype=float)]
        if not shapes_ok or not all(np.all(np.isfinite(a)) for a in values):
            raise WeightsFileError(f"mapping weights file {path} is corrupt (layer shapes "
                                   f"{[a.shape for a in arrays.values()]} do not match "
                                   f"{layer_sizes}, or a value is not finite). {hint}")
        try:
            return cls(net, domain, edge_omega_low_rad_s=arrays["edge_omega_low_rad_s"],
                       edge_omega_high_rad_s=arrays["edge_omega_high_rad_s"],
                       metadata=metadata, **scaling)
        except (TypeError, ValueError) as error:
            raise WeightsFileError(f"mapping weights file {path} is corrupt "
                                   f"({type(error).__name__}: {error}). {hint}") from error
