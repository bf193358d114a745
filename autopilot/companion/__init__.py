"""Companion mode: the tracker and the avoidance in their own process, steering a flight controller
(ArduSub, or ``ukwial autopilot`` standing in for it) over MAVLink, as component 196."""
