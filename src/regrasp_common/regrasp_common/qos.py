"""QoS profiles of the graph (STYLE.md: latched model outputs, reliable commands, sensor data)."""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

LATCHED = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""Latest value for late subscribers: /robot_description, belief outputs, plans."""
COMMANDS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
"""Commands, reliable: trajectories (one at a time)."""
STREAMS = QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)
"""State streams that must not drop: joint states and contacts, on both ends. Reliable is not
enough: a KEEP_LAST writer (and reader) overwrites the oldest sample its history holds,
acknowledged or not, so a reader slower than the lockstep sim lost states with depth 10.
1000 samples are 20 s of sim time at 50 Hz, far more than any reader lags."""
SENSOR = qos_profile_sensor_data
"""Best-effort camera streams; a RELIABLE subscriber would not match them."""
FRAMES = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""The lockstep sim's depth streams: one frame per set-up, so it must not be dropped (a
best-effort ~1 MB cloud is, on a loaded machine) and a late subscriber gets the latest.
``SENSOR`` subscribers match it too (best effort to them); perception subscribes with both."""
CLOCK = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)
"""/clock as rclpy's time source subscribes it (best effort)."""
