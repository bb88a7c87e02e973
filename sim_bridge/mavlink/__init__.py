"""sim_bridge on the wire: a PX4-compatible MAVLink vehicle (DESIGN 5.4).

PX4 speaks MAVLink 2; pymavlink picks its wire version from ``MAVLINK20`` when it is
first imported, so it is set here, before any module of this package imports it.
"""

import os

os.environ.setdefault("MAVLINK20", "1")
