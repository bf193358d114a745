"""P1 over vcan0 and the UDP sonar: the contact on the paper's collision course is confirmed within five
scans, and its course and speed reach the ground station (AIS_VESSEL, COLLISION) close to the truth."""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.modes import Mode
from ukwial.stack import ROOT

P1 = ROOT / "sitl" / "scenarios" / "p1.toml"
SCAN_S = 8.1  # long-range profile: 45 pings of 120 m (0.16 s round trip, 50 Hz ticks)


def test_p1_contact_reaches_the_ground_station(stack_factory, tmp_path):
    stack = stack_factory(lockstep=True, scenario=P1)
    # Avoidance off: the collision course itself is what the estimates are checked on.
    stack.config = tmp_path / "no-avoidance.toml"
    stack.config.write_text("[avoidance]\nenabled = false\n")
    gcs = stack.start()
    stack.wait_sim_time(3.0, 60)
    assert gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mavlink.MAV_RESULT_ACCEPTED
    ack = gcs.command(mavlink.MAV_CMD_DO_SET_MODE, 1, Mode.AUTO)
    print("AUTO:", ack.result, [m.text for m in gcs.seen if m.get_type() == "STATUSTEXT"])
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    first = gcs.wait_for("AIS_VESSEL", 300)
    t_first = stack.sim_time()
    stack.wait_sim_time(110.0, 300)
    gcs.drain()
    truth = stack.truth()
    entered = next(s["t_s"] for s in truth if _in_sector(s))
    print(f"contact in the sector at {entered:.1f} s, first AIS_VESSEL at about {t_first:.1f} s")
    assert t_first - entered <= 5 * SCAN_S + 2.0
    last = [m for m in gcs.seen if m.get_type() == "AIS_VESSEL"][-1]
    print(f"AIS_VESSEL: COG {last.COG / 100:.1f} deg, {last.velocity / 100:.2f} m/s ({first.name})")
    # 3 sigma of the tracker's own covariance at this stage (3.6 deg, 0.06 m/s, in-process test).
    assert abs(math.remainder(math.radians(last.COG / 100 - 270.0), 2 * math.pi)) < math.radians(11.0)
    assert abs(last.velocity / 100 - 1.0) < 0.2
    coll = [m for m in gcs.seen if m.get_type() == "COLLISION"]
    assert coll and coll[-1].threat_level == mavlink.MAV_COLLISION_THREAT_LEVEL_HIGH
    assert coll[-1].horizontal_minimum_delta < 15.0 and coll[-1].time_to_minimum_delta > 0


def _in_sector(s, half_sector_deg=60.0, range_m=120.0) -> bool:
    own, c = s["own"], s["contacts"][0]
    dn, de = c["north_m"] - own["north_m"], c["east_m"] - own["east_m"]
    rel = math.degrees(math.remainder(math.atan2(de, dn) - own["heading_rad"], 2 * math.pi))
    return math.hypot(dn, de) <= range_m and abs(rel) <= half_sector_deg
