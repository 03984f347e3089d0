"""Scenario loading and validation: shipped roads by name, files by path, errors naming fields."""

import pytest

from abs_plant.road import (ScenarioError, field_scenario_names, load_scenario, parse_scenario,
                            report_scenario_names, shipped_scenario_names)

pytestmark = pytest.mark.unit

SHIPPED = ["dry", "dry_to_ice", "ice", "ice_to_dry", "snow", "wet"]


def test_the_six_roads_of_the_design_are_shipped_with_their_theta():
    assert report_scenario_names() == SHIPPED
    assert field_scenario_names() == [f"{name}_field" for name in SHIPPED]
    assert shipped_scenario_names() == sorted(SHIPPED + field_scenario_names())
    thetas = {name: [s.theta for s in load_scenario(name).road] for name in SHIPPED}
    assert thetas == {"dry": [0.425], "wet": [1.667], "snow": [4.0], "ice": [8.0],
                      "dry_to_ice": [0.425, 8.0], "ice_to_dry": [8.0, 0.425]}
    assert all(load_scenario(name).initial_speed_m_s == 33.33 for name in SHIPPED)


def test_theta_is_piecewise_constant_in_travelled_distance():
    scenario = load_scenario("dry_to_ice")
    assert [scenario.theta_at(x) for x in (0.0, 9.999, 10.0, 500.0)] == [0.425, 0.425, 8.0, 8.0]
    # Before the first breakpoint (a negative distance) the first segment holds, on a uniform
    # road (its own fast path) as on one with a jump.
    assert scenario.theta_at(-1.0) == 0.425
    uniform = load_scenario("wet")
    assert [uniform.theta_at(x) for x in (-1.0, 0.0, 1e4)] == [uniform.road[0].theta] * 3


def test_unknown_name_lists_the_shipped_scenarios():
    with pytest.raises(ScenarioError) as error:
        load_scenario("gravel")
    assert "gravel" in str(error.value)
    for name in SHIPPED:
        assert name in str(error.value)


def test_a_scenario_file_loads_by_path_with_sensors(tmp_path):
    path = tmp_path / "wet_noisy.yaml"
    path.write_text("name: wet_noisy\nv0: 20\nroad:\n  - {from_x: 0, theta: 1.667}\n"
                    "sensors: {omega_noise_std_rad_s: 0.05, encoder_teeth: 48, seed: 3}\n")
    scenario = load_scenario(str(path))
    assert scenario.name == "wet_noisy" and scenario.initial_speed_m_s == 20.0
    assert scenario.sensors.omega_noise_std_rad_s == 0.05
    assert scenario.sensors.encoder_teeth == 48 and scenario.sensors.seed == 3


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(ScenarioError, match="cannot read scenario file"):
        load_scenario(str(tmp_path / "nope.yaml"))


@pytest.mark.parametrize("text, field", [
    ("road: [{from_x: 0, theta: 0}]", "road[0].theta"),
    ("road: [{from_x: 0, theta: -1}]", "road[0].theta"),
    ("v0: 0\nroad: [{from_x: 0, theta: 1}]", "v0"),
    ("v0: -3\nroad: [{from_x: 0, theta: 1}]", "v0"),
    ("v0: .nan\nroad: [{from_x: 0, theta: 1}]", "v0"),
    ("road: [{from_x: 0, theta: 1}, {from_x: 0, theta: 2}]", "road[1].from_x"),
    ("road: [{from_x: 0, theta: 1}, {from_x: 20, theta: 2}, {from_x: 10, theta: 3}]",
     "road[2].from_x"),
    ("road: [{from_x: 5, theta: 1}]", "road[0].from_x"),
    ("road: [{from_x: 0, theta: 1}]\nfriction: 3", "friction"),
    ("road: [{from_x: 0, theta: 1, mu: 2}]", "road[0].mu"),
    ("road: [{from_x: 0}]", "road[0].theta"),
    ("road: [{from_x: 0, theta: dry}]", "road[0].theta"),
    ("road: []", "road"),
    ("v0: 30", "road"),
    ("road: [{from_x: 0, theta: 1}]\nsensors: {omega_noise_std_rad_s: -1}",
     "sensors.omega_noise_std_rad_s"),
    ("road: [{from_x: 0, theta: 1}]\nsensors: {encoder_teeth: 2.5}", "sensors.encoder_teeth"),
    ("road: [{from_x: 0, theta: 1}]\nsensors: {noise: 1}", "sensors.noise"),
])
def test_invalid_scenarios_name_the_field(text, field):
    with pytest.raises(ScenarioError) as error:
        parse_scenario(text, origin="bad.yaml")
    assert f"'{field}'" in str(error.value)
    assert "bad.yaml" in str(error.value)


@pytest.mark.parametrize("text", ["road: [{from_x: 0, theta: 1}", "- just\n- a list", "42", ""])
def test_malformed_yaml_is_a_clear_error(text):
    with pytest.raises(ScenarioError, match="bad.yaml"):
        parse_scenario(text, origin="bad.yaml")


@pytest.mark.unit
def test_a_field_scenario_pickles_to_an_equal_one():
    """Benchmark workers receive scenarios through multiprocessing."""
    import pickle

    scenario = load_scenario("dry_to_ice_field")
    copy = pickle.loads(pickle.dumps(scenario))
    assert copy == scenario and dict(copy.vehicle) == dict(scenario.vehicle)
    assert copy.brake == scenario.brake and copy.theta_at(50.0) == scenario.theta_at(50.0)
