"""Wire formats and device I/O: DroneCAN on python-can, the Water Linked DVL, MAVLink sockets.

The lowest layer: ``estimation``, ``autopilot`` and ``sitl`` import from here, never the reverse.
"""
