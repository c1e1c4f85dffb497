"""The QoS profiles of the graph's topics (samples, /clock, diagnostics) and of each topic of the interface table."""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from reactor_control.loop.interface import TOPICS

#: Samples a reader may fall behind a writer without losing one. Lockstep does not wait for the runner's
#: monitor or the recorder, which on a loaded machine can lag by thousands of samples; Fast DDS allocates
#: the history as it fills, so the depth costs memory only for samples actually held.
HISTORY_DEPTH = 100_000

#: every stamped sample (temperature, setpoint, disturbance, control_input, ...): reliable, volatile,
#: KEEP_LAST HISTORY_DEPTH. A reliable volatile reader matches what `ros2 topic pub` offers by default
#: (reliable, volatile) as well as a transient-local writer; volatile writers give a late joiner (`ros2 topic
#: echo`, a controller started after the plant) the next sample, never a backlog of HISTORY_DEPTH old ones:
#: lockstep samples repeat until answered and real-time ones come every h.
SAMPLE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=HISTORY_DEPTH,
                        reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
#: /clock: reliable and as deep as the samples, so that a lagging recorder keeps every tick.
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=HISTORY_DEPTH,
                       reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
DIAGNOSTICS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                             reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

#: the profiles by the names the interface table gives them
QOS_PROFILES = {"sample": SAMPLE_QOS, "clock": CLOCK_QOS, "diagnostics": DIAGNOSTICS_QOS}
#: the QoS the graph's nodes publish each of its topics with, by the topic's last name component
TOPIC_QOS = {topic.base: QOS_PROFILES[topic.qos] for topic in TOPICS}
