"""The UKWIAL software-in-the-loop simulator: dynamics plus devices speaking their real protocols.

It imports only ``drivers`` (wire formats); it never sees the autopilot's code or state.
"""
