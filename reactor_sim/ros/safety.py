"""
The safety stop of a node in the plant's place, and the plant's check that it is the only loop on its topics.

An alarm (a temperature beyond safety_limit, a second plant or loop on the same topics) stops the integration
with an ERROR, logged and on diagnostics; `running` false -> true (or the plant's ``~/start``) re-arms it.
"""
from __future__ import annotations

from reactor_sim.ros.diagnostics import Diagnostics
from reactor_sim.ros.sim_time import wall_timer

#: how often the plant counts the publishers on its temperature and clock topics (wall s)
SINGLE_PLANT_CHECK_S = 0.5


class Alarm:
    """A node's safety stop: ``raised`` holds the integration until it is re-armed."""

    def __init__(self, node, diagnostics: Diagnostics):
        self.node = node
        self.diagnostics = diagnostics
        self.raised = False

    def trip(self, reason: str) -> None:
        """Stop: an ERROR with the reason, logged and on diagnostics."""
        self.raised = True
        self.node.get_logger().error(reason)
        self.diagnostics.report(Diagnostics.ERROR, reason)

    def rearm(self, message: str) -> None:
        """After an alarm: clear it, saying so (OK); nothing when none is raised."""
        if self.raised:
            self.raised = False
            self.node.get_logger().info(message)
            self.diagnostics.report(Diagnostics.OK, message)


class SinglePlantCheck:
    """
    Two plants in one namespace (a second one started by mistake) would both answer the controller.

    The first that sees another publisher on its temperature topic trips its alarm. Another publisher on the
    clock alone is another loop, once it is seen on two checks in a row (a second plant's clock may be
    discovered a moment before its temperature).
    """

    def __init__(self, node, alarm: Alarm, temperature_pub, clock_pub):
        self.node = node
        self.alarm = alarm
        self.temperature_pub = temperature_pub
        self.clock_pub = clock_pub
        self.clock_clash_seen = False
        wall_timer(node, SINGLE_PLANT_CHECK_S, self.check)

    def check(self) -> None:
        clock_clash = self.node.count_publishers(self.clock_pub.topic_name) > 1
        confirmed_clock_clash, self.clock_clash_seen = clock_clash and self.clock_clash_seen, clock_clash
        for publisher, other, clash in (
                (self.temperature_pub, "another plant runs in this namespace", True),
                (self.clock_pub, "another loop publishes sim time on this clock (start namespaced loops with "
                                 "-r __ns:=/NS: their clock is /NS/clock)", confirmed_clock_clash)):
            topic = publisher.topic_name
            publishers = self.node.count_publishers(topic)
            if publishers > 1 and clash and not self.alarm.raised:
                self.alarm.trip(f"{publishers} publishers on {topic}: {other}; integration stopped")
