"""The constrained method: steer the admissible course nearest the way back to the track.

``candidates`` generates plans (each a named generator), ``rollout`` predicts them, ``score`` orders
them, ``planner`` picks the best, ``replan`` decides when a new plan replaces the one under way, and
``follower`` steers the plan cycle by cycle. See docs/avoidance.md.
"""
