"""The parameter protocol on the config alone: replies, the new config, refusals."""

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot import params as parameters
from autopilot.config import AutopilotConfig
from autopilot.param_protocol import handle_param, param_name


def set_db(value: float, target: int = 1) -> mavlink.MAVLink_param_set_message:
    return mavlink.MAVLink_param_set_message(target, 1, b"AVD_DB", value, mavlink.MAV_PARAM_TYPE_REAL32)


def test_a_set_in_range_changes_the_config_and_tells_every_link():
    config = AutopilotConfig()
    out = handle_param(set_db(30.0), config)
    assert out.config is not config and out.config.avoidance.safe_distance_m == 30.0
    assert out.rejected is None and out.to_sender == []
    (reply,) = out.to_all
    assert param_name(reply.param_id) == "AVD_DB" and reply.param_value == 30.0


def test_a_set_out_of_range_is_refused_and_answered_with_the_value_in_force():
    config = AutopilotConfig()
    out = handle_param(set_db(1e6), config)
    assert out.config is config and out.rejected == "param_range" and "AVD_DB" in out.warning
    assert out.to_all[0].param_value == config.avoidance.safe_distance_m


def test_an_unknown_name_is_counted_and_not_answered():
    msg = mavlink.MAVLink_param_set_message(1, 1, b"NO_SUCH", 1.0, mavlink.MAV_PARAM_TYPE_REAL32)
    out = handle_param(msg, AutopilotConfig())
    assert out.rejected == "param_unknown" and not out.to_all and not out.to_sender


def test_another_systems_params_are_left_alone():
    config = AutopilotConfig()
    out = handle_param(set_db(30.0, target=7), config)
    assert out.config is config and not out.to_all and out.rejected is None


def test_another_components_params_are_left_alone():
    """A PARAM_SET for a companion (component 196 of our system) is its, not ours."""
    msg = mavlink.MAVLink_param_set_message(1, 196, b"AVD_DB", 30.0, mavlink.MAV_PARAM_TYPE_REAL32)
    out = handle_param(msg, AutopilotConfig())
    assert out.config.avoidance.safe_distance_m == AutopilotConfig().avoidance.safe_distance_m
    assert out.to_all == [] and out.to_sender == []


def test_the_list_is_every_param_to_the_sender_and_a_read_by_name_one():
    config = AutopilotConfig()
    listed = handle_param(mavlink.MAVLink_param_request_list_message(1, 1), config).to_sender
    assert [param_name(m.param_id) for m in listed] == [p.name for p in parameters.PARAMS]
    read = handle_param(mavlink.MAVLink_param_request_read_message(1, 1, b"AVD_DB", -1), config).to_sender
    assert len(read) == 1 and read[0].param_value == config.avoidance.safe_distance_m
