"""The QoS profiles of the graph's topics: samples, latched samples, /clock, diagnostics."""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: Samples a reader may fall behind a writer without losing one. Lockstep does not wait for the runner's
#: monitor or the recorder, which on a loaded machine can lag by thousands of samples; Fast DDS allocates
#: the history as it fills, so the depth costs memory only for samples actually held.
HISTORY_DEPTH = 100_000

#: every stamped sample (temperature, control_input, ...): reliable, KEEP_LAST HISTORY_DEPTH.
SAMPLE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=HISTORY_DEPTH,
                        reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
#: setpoint and disturbance: as SAMPLE_QOS, and a late joiner receives the values already published.
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=HISTORY_DEPTH,
                         reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: /clock: reliable and as deep as the samples, so that a lagging recorder keeps every tick.
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=HISTORY_DEPTH,
                       reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
DIAGNOSTICS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                             reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
