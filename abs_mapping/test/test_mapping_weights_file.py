"""The weights file: round trip, and every bad file refused with the retrain hint."""

import json

import numpy as np
import pytest

from abs_mapping.mapping_net import (SlipMap, WEIGHTS_FILE_FORMAT, WeightsFileError,
                                     plant_parameters_hash, shipped_weights_path)
from abs_plant.quarter_car import VehicleParameters

pytestmark = pytest.mark.unit

PARAMS = VehicleParameters()


def _stored_arrays():
    with np.load(shipped_weights_path(), allow_pickle=False) as stored:
        return {name: stored[name] for name in stored.files}


def _write(path, arrays):
    with open(path, "wb") as stream:
        np.savez(stream, **arrays)
    return path


def _with_metadata(**changes):
    arrays = _stored_arrays()
    metadata = json.loads(str(arrays["metadata"]))
    metadata.update(changes)
    arrays["metadata"] = np.array(json.dumps(metadata))
    return arrays


def _assert_refused(path, reason, params=PARAMS):
    with pytest.raises(WeightsFileError) as caught:
        SlipMap.load(path, params)
    message = str(caught.value)
    assert reason in message
    assert f"train_mapping --out {path}" in message
    assert "python3 -m abs_mapping.train" in message


def test_save_and_load_round_trip(tmp_path):
    shipped = SlipMap.load(shipped_weights_path(), PARAMS)
    copy_path = tmp_path / "copy.npz"
    shipped.save(copy_path)
    copy = SlipMap.load(copy_path, PARAMS)
    thetas = np.geomspace(0.3, 12.0, 9)[:, None]
    omegas = np.linspace(0.0, 180.0, 11)[None, :]
    np.testing.assert_array_equal(copy.reference_slip_ratios(thetas, omegas),
                                  shipped.reference_slip_ratios(thetas, omegas))
    assert copy.metadata == shipped.metadata
    for key in ("domain", "normalisation", "final_loss_normalised_mse", "training_config",
                "training_config_hash", "plant_parameters_hash", "layer_sizes"):
        assert key in copy.metadata
    assert copy.metadata["format"] == WEIGHTS_FILE_FORMAT


def test_missing_file_is_refused(tmp_path):
    _assert_refused(tmp_path / "nowhere.npz", "not found")


def test_garbage_file_is_refused(tmp_path):
    path = tmp_path / "garbage.npz"
    path.write_bytes(b"this is not a zip archive at all" * 10)
    _assert_refused(path, "corrupt")


def test_truncated_file_is_refused(tmp_path):
    path = tmp_path / "truncated.npz"
    path.write_bytes(shipped_weights_path().read_bytes()[:5000])
    _assert_refused(path, "corrupt")


def test_file_without_a_layer_is_refused(tmp_path):
    arrays = _stored_arrays()
    del arrays["weights_2"]
    _assert_refused(_write(tmp_path / "short.npz", arrays), "corrupt")


def test_metadata_that_is_not_json_is_refused(tmp_path):
    arrays = _stored_arrays()
    arrays["metadata"] = np.array("{not json")
    _assert_refused(_write(tmp_path / "bad_json.npz", arrays), "corrupt")


def test_metadata_without_the_plant_hash_is_refused(tmp_path):
    arrays = _stored_arrays()
    metadata = json.loads(str(arrays["metadata"]))
    del metadata["plant_parameters_hash"]
    arrays["metadata"] = np.array(json.dumps(metadata))
    _assert_refused(_write(tmp_path / "no_hash.npz", arrays), "corrupt")


def test_pickled_object_arrays_are_refused(tmp_path):
    arrays = _stored_arrays()
    arrays["weights_0"] = np.array([object()], dtype=object)
    _assert_refused(_write(tmp_path / "pickle.npz", arrays), "corrupt")


def test_non_finite_weight_is_refused(tmp_path):
    arrays = _stored_arrays()
    arrays["weights_1"] = arrays["weights_1"].copy()
    arrays["weights_1"][2, 3] = np.nan
    _assert_refused(_write(tmp_path / "nan.npz", arrays), "not finite")


def test_wrong_layer_shape_is_refused(tmp_path):
    arrays = _stored_arrays()
    arrays["weights_1"] = arrays["weights_1"][:, :15]
    _assert_refused(_write(tmp_path / "shape.npz", arrays), "do not match")


def test_other_file_format_is_refused(tmp_path):
    path = _write(tmp_path / "format.npz", _with_metadata(format=WEIGHTS_FILE_FORMAT + 1))
    _assert_refused(path, "format")


def test_invalid_domain_is_refused(tmp_path):
    path = _write(tmp_path / "domain.npz",
                  _with_metadata(domain={"theta_min": 5.0, "theta_max": 1.0,
                                         "speed_min_m_s": 3.0, "speed_max_m_s": 45.0}))
    _assert_refused(path, "corrupt")


def test_file_for_other_tyre_parameters_is_refused():
    other_tyre = PARAMS.with_overrides(**{"tire.mu_static": 1.5})
    assert plant_parameters_hash(other_tyre) != plant_parameters_hash(PARAMS)
    _assert_refused(shipped_weights_path(), "other plant parameters", params=other_tyre)


def test_file_for_another_wheel_radius_is_refused():
    _assert_refused(shipped_weights_path(), "other plant parameters",
                    params=PARAMS.with_overrides(wheel_radius_m=0.3))


def test_parameters_the_surface_does_not_depend_on_leave_the_file_valid():
    # Mass, inertia, brake gain and actuator limits do not enter lambda*(theta, omega).
    heavier = PARAMS.with_overrides(mass_kg=300.0, wheel_inertia_kg_m2=1.2,
                                    brake_gain_nm_per_bar=30.0, pressure_max_bar=150.0)
    assert plant_parameters_hash(heavier) == plant_parameters_hash(PARAMS)
    SlipMap.load(shipped_weights_path(), heavier)
