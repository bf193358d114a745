"""One TOML format for the CLI, the SITL and the tests; unknown keys and bad types are fatal."""

from pathlib import Path

import pytest

from autopilot.config import AutopilotConfig
from drivers.errors import ConfigError
from sitl.model import VehicleModel
from sitl.scenario import Scenario, packaged_scenario

ROOT = Path(__file__).resolve().parents[1]


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "c.toml"
    p.write_text(text)
    return p


def test_shipped_files_load():
    AutopilotConfig.load(ROOT / "deploy" / "vehicle.toml")
    assert AutopilotConfig.load(ROOT / "deploy" / "companion.toml").companion.component_id == 196
    Scenario.load(packaged_scenario("box"))
    VehicleModel.load()


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("[control]\nheading_kpp = 1.0\n", "unknown key"),
        ("[control]\nheading_kp = 'fast'\n", "expected a number"),
        ("[control]\nheading_kp = -1.0\n", "must be positive"),
        ("[can]\nbus = 'vcan0'\n", "INTERFACE:CHANNEL"),
        ("[can]\nbus = 'udp_multicast:239.1.1.1'\n", "udp_multicast"),
        ("[dvl]\naddress = 'localhost'\n", "HOST:PORT"),
        ("[mission]\ntrack = [[1.0, 2.0, 3.0]]\n", "expected 2 items"),
        ("[vehicle]\nsystem_id = 0\n", "1..255"),
        ("[control\n", "not valid TOML"),
        ("[navigation]\naccel_noise_mps2 = nan\n", "finite"),
        ("[companion]\ncomponent_id = 0\n", "1..255"),
        ("[companion]\nsetpoint_rate_hz = 0.2\n", "setpoint_rate_hz"),
    ],
)
def test_broken_autopilot_config_is_a_clear_error(tmp_path, text, fragment):
    with pytest.raises(ConfigError, match=fragment):
        AutopilotConfig.load(write(tmp_path, text))


def test_broken_scenario_is_a_clear_error(tmp_path):
    with pytest.raises(ConfigError, match="unknown key"):
        Scenario.load(write(tmp_path, "[vehicle]\nnorth = 1.0\n"))
    with pytest.raises(ConfigError, match="physics_dt_s"):
        Scenario.load(write(tmp_path, "[sim]\nphysics_dt_s = 0.5\n"))
    with pytest.raises(ConfigError, match="cannot read"):
        Scenario.load(tmp_path / "missing.toml")


def test_sonar_scan_overrides(tmp_path):
    cfg = AutopilotConfig.load(
        write(tmp_path, "[sonar]\nprofile = 'ping360'\nrange_m = 30.0\nsamples = 600\n")
    )
    prof = cfg.sonar.scan_profile()
    assert (prof.range_m, prof.samples, prof.half_sector_deg) == (30.0, 600, 45.0)
    assert prof.sample_m == pytest.approx(0.05, abs=1e-3)  # 30 m over 600 samples
    with pytest.raises(ConfigError, match="samples"):
        AutopilotConfig.load(write(tmp_path, "[sonar]\nsamples = 5000\n"))
