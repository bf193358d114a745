"""The vehicle autopilot: guidance -> (avoidance) -> control -> allocation, with modes and arming."""
