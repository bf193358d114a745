"""The UKWIAL model: top speed, determinism, RK4 against a closed form."""

import math

import numpy as np
import pytest

from drivers.thrusters import ThrusterLayout
from sitl.model import VehicleModel, initial_state, rk4_step
from sitl.scenario import Scenario, packaged_scenario
from sitl.simulator import Simulator


def run(model: VehicleModel, thrust: np.ndarray, seconds: float, dt: float = 0.01) -> np.ndarray:
    B = ThrusterLayout().matrix()
    x = initial_state(0.0, 0.0, 0.0)
    for _ in range(round(seconds / dt)):
        x = rk4_step(x, thrust, dt, model, B)
    return x


def test_top_speed_at_full_forward_thrust_is_1_5_mps_within_2_percent():
    model = VehicleModel.load()
    lay = ThrusterLayout()
    x = run(model, np.full(4, lay.max_forward_n), 120.0)
    assert x[3] == pytest.approx(1.5, rel=0.02)
    assert abs(x[4]) < 1e-6 and abs(x[5]) < 1e-6  # symmetric layout: no sway, no yaw
    assert np.allclose(x[6:10], lay.max_forward_n, atol=1e-3)  # thrusters settled at their command


def test_full_surge_force_and_yaw_moment_match_the_model_notes():
    B = ThrusterLayout().matrix()
    assert (B @ np.full(4, 220.0))[0] == pytest.approx(622.25, abs=0.1)
    assert abs((B @ np.array([-220.0, 220.0, -220.0, 220.0]))[2]) == pytest.approx(466.7, abs=0.5)


def test_thruster_lag_is_first_order_with_the_configured_time_constant():
    model = VehicleModel.load()
    tau = model.thrusters.time_constant_s
    x = run(model, np.array([100.0, 100.0, 100.0, 100.0]), tau, dt=0.001)
    assert x[6] == pytest.approx(100.0 * (1 - math.exp(-1.0)), rel=1e-3)


def test_yaw_decays_as_the_damping_predicts_without_thrust():
    model = VehicleModel.load()
    B = ThrusterLayout().matrix()
    x = initial_state(0.0, 0.0, 0.0)
    x[5] = 1e-4  # tiny rate: the linear damping dominates
    for _ in range(100):
        x = rk4_step(x, np.zeros(4), 0.01, model, B)
    assert x[5] == pytest.approx(1e-4 * math.exp(model.damping.n_r / model.m33 * 1.0), rel=1e-3)


def test_simulator_is_deterministic_for_a_seed():
    scenario = Scenario.load(packaged_scenario("box"))

    def trace() -> list[float]:
        sim = Simulator(scenario, VehicleModel.load())
        sim.command([4000, 4000, 4000, 4000, 0, 0])
        out = []
        for _ in range(50):
            sim.advance()
            out.extend([sim.ahrs().heading_rad, sim.dvl_velocity().vx_mps])
        return out

    assert trace() == trace()
