"""One TOML format for the CLI, the SITL and the tests; unknown keys and bad types are fatal."""

from pathlib import Path

import pytest

from autopilot import params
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


def _toml_value(value: float, spec) -> str:
    return str(int(value)) if spec.kind == params.INT32 else repr(float(value))


def _ranged(spec) -> bool:
    """A number with a range (a choice is an index, a boolean key's range is its type)."""
    current = getattr(getattr(AutopilotConfig(), spec.section), spec.key)
    return not spec.choices and not isinstance(current, bool)


@pytest.mark.parametrize("spec", [s for s in params.PARAMS if _ranged(s)], ids=lambda s: s.name)
def test_config_file_and_param_set_agree_on_every_parameter(tmp_path, spec):
    """The file's checks and PARAM_SET's are one: beyond a parameter's range both refuse, within it
    both give the same configuration."""
    base = AutopilotConfig()
    step = 1 if spec.kind == params.INT32 else max(1e-3, 0.01 * (spec.maximum - spec.minimum))
    for bad in (spec.maximum + step, spec.minimum - step):
        with pytest.raises(params.ParamError):
            params.with_value(base, spec, bad)
        path = write(tmp_path, f"[{spec.section}]\n{spec.key} = {_toml_value(bad, spec)}\n")
        with pytest.raises(ConfigError, match=spec.section):
            AutopilotConfig.load(path)
    for good in (spec.minimum, spec.maximum):
        try:
            by_param = params.with_value(base, spec, good)
        except params.ParamError:
            by_param = None  # refused by a section's cross-check (e.g. hold speed above max speed)
        path = write(tmp_path, f"[{spec.section}]\n{spec.key} = {_toml_value(good, spec)}\n")
        if by_param is None:
            with pytest.raises(ConfigError):
                AutopilotConfig.load(path)
        else:
            assert AutopilotConfig.load(path) == by_param


def test_defaults_are_within_every_parameter_range():
    base = AutopilotConfig()
    for spec in params.PARAMS:
        params.check(spec, params.get(base, spec))


def test_command_line_overrides_meet_the_file_checks():
    from ukwial.runtime import with_overrides

    far = AutopilotConfig().mission.max_distance_m + 1.0
    with pytest.raises(ConfigError, match=r"command line: mission\.track point"):
        with_overrides(AutopilotConfig(), track=[(far, 0.0)])
    with pytest.raises(ConfigError, match="command line"):
        with_overrides(AutopilotConfig(), mavlink=["udpin:127.0.0.1:14550"], forward=["udpin:127.0.0.1:1"])
