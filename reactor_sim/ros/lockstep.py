"""
The lockstep protocol of a node in the plant's place (the plant node, the tclab node): steps 1 and 4.

docs/architecture.md, lockstep protocol: sample k is published stamped t_k = k·h, with /clock = t_k at every
clock_interval-th sample, at a re-published one and at the last; the node steps k -> k+1 only with the
control_input and the disturbance stamped t_k. A sample unanswered for retry_interval is re-published; an
input missing for controller_timeout whose publisher is still matched is a slow node (WARN, the loop waits:
sim time does not depend on wall time); one without a matched publisher for controller_timeout is gone (ERROR,
the node's exit code EXIT_INPUT_GONE). In real time the node uses the sample counter, the stamps and the latest
inputs only (/clock at every sample).
"""
from __future__ import annotations

import math
import time
from typing import Callable

from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from reactor_sim.ros.diagnostics import Diagnostics
from reactor_sim.ros.qos import CLOCK_QOS, SAMPLE_QOS
from reactor_sim.ros.safety import Alarm
from reactor_sim.ros.sim_time import feed_sim_time
from reactor_sim.ros.stamps import in_lookahead_window, sample_stamp_ns, set_stamp
from reactor_sim.sample_grid import sample_count

#: the exit code of a lockstep node whose input's node is gone
EXIT_INPUT_GONE = 3
#: the held disturbances are cleared of past stamps once they are more than this many
HELD_DISTURBANCES = 8
INPUTS = ("control_input", "disturbance")


class Lockstep:
    """
    The samples of a node in the plant's place: their counter k and stamps, /clock, the inputs by stamp.

    ``settings`` is the node's live settings (running, end_time, controller_timeout, retry_interval), read at
    every use. ``inputs`` maps control_input and disturbance to the node's callbacks (JointState, SAMPLE_QOS;
    their matched publishers tell a gone node from a slow one). ``publish_sample`` is the node's: its topics
    stamped with ``begin_sample()``'s stamp, then ``publish_clock``; ``step(u, d)`` is the node's step with the
    inputs of the current sample.
    """

    def __init__(self, node, diagnostics: Diagnostics, alarm: Alarm, settings: dict, *, h: float, enabled: bool,
                 clock_interval: int, inputs: dict, publish_sample: Callable[[], None],
                 step: Callable[[float, float], None]):
        self.node = node
        self.diagnostics = diagnostics
        self.alarm = alarm
        self.settings = settings
        self.h = h
        self.enabled = enabled
        self.clock_interval = clock_interval
        self.publish_sample = publish_sample
        self.step = step
        self.clock_msg = Clock()
        self.clock_pub = diagnostics.create_publisher(Clock, "/clock", CLOCK_QOS)
        self.inputs = {name: diagnostics.create_subscription(JointState, name, inputs[name], SAMPLE_QOS)
                       for name in INPUTS}
        #: since when (wall) each input has had no matched publisher
        self.unmatched_since: dict[str, float] = {}
        self.restart()

    def restart(self) -> None:
        """Sample 0, no input yet, nothing published."""
        self.k = 0
        self.stamp = 0
        self.u = None
        self.u_stamp = -1
        self.d = 0.0
        self.disturbances: dict[int, float] = {}
        self.stepped = False
        self.final_answered = False
        self.published_at = 0.0
        self.sample_since = 0.0

    @property
    def last_k(self) -> float:
        """Return the index of the sample at end_time (inf: none)."""
        end = self.settings["end_time"]
        return math.inf if math.isinf(end) else sample_count(end, self.h)

    def start(self) -> None:
        """
        Lockstep: begin or resume.

        Publish sample 0, or step if the current sample was answered while paused (the watchdog re-publishes
        it otherwise).
        """
        self.sample_since = time.monotonic()
        if self.published_at:
            self.try_step()
        else:
            self.publish_sample()

    def begin_sample(self) -> tuple[int, bool]:
        """Return the stamp t_k of the sample about to be published, and whether it carries a /clock tick."""
        stamp = sample_stamp_ns(self.k, self.h)
        republished = stamp == self.stamp
        if not republished:
            self.sample_since = time.monotonic()
        self.stamp = stamp
        tick = not self.enabled or republished or self.k % self.clock_interval == 0 or self.k >= self.last_k
        return stamp, tick

    def publish_clock(self, stamp: int, tick: bool) -> None:
        """/clock = t_k when the sample carries a tick; the node's own clock at t_k in any case."""
        set_stamp(self.clock_msg.clock, stamp)
        if tick:
            self.clock_pub.publish(self.clock_msg)
        feed_sim_time(self.node, self.clock_msg)
        self.published_at = time.monotonic()

    def next_sample(self) -> bool:
        """Count the node's step to sample k+1; True for its first step."""
        self.k += 1
        first, self.stepped = not self.stepped, True
        return first

    def take_u(self, u: float, stamp: int) -> None:
        """
        Take a control_input (checked by the node), stamped ``stamp``.

        Lockstep: step if it completes the sample.
        """
        self.u = u
        self.u_stamp = stamp
        if self.k >= self.last_k and stamp == self.stamp:
            self.final_answered = True     # the loop is done: nothing to time out on from here
        if self.enabled:
            self.try_step()

    def take_d(self, d: float, stamp: int) -> None:
        """
        Take a disturbance (checked by the node), stamped ``stamp``.

        Lockstep: held for its sample when in the look-ahead window (counted as ignored when after it), step
        if it completes the sample.
        """
        self.d = d
        if not self.enabled:
            return
        if in_lookahead_window(stamp, self.stamp, self.h):
            self.disturbances[stamp] = d
        elif stamp > self.stamp:
            self.diagnostics.count("ignored_disturbance_stamp")
        if stamp == self.stamp:
            self.try_step()

    def try_step(self) -> None:
        """
        Protocol step 4: step once both inputs of the current sample are here.

        Only while running, with no alarm, before end_time.
        """
        if (self.u_stamp == self.stamp and self.stamp in self.disturbances and self.settings["running"]
                and not self.alarm.raised and self.k < self.last_k):
            self.u_stamp = -1
            d = self.disturbances.pop(self.stamp)
            if len(self.disturbances) > HELD_DISTURBANCES:
                for stamp in [s for s in self.disturbances if s < self.stamp]:
                    del self.disturbances[stamp]
            self.step(self.u, d)

    def watch(self) -> None:
        """
        Watch the current sample: re-publish it unanswered; stop with an error only when an input's node is gone.

        A sample unanswered for controller_timeout is a stall; it ends the experiment only when the missing
        input has had no matched publisher for controller_timeout (its node exited, or left the graph when its
        DDS lease ran out). A publisher still matched is a slow node (a loaded machine, a stopped process): the
        node reports WARN and waits, since sim time does not depend on wall time.
        """
        if (not self.enabled or not self.settings["running"] or self.alarm.raised
                or self.node.exit_code is not None):
            return
        missing = [name for name, here in (("control_input", self.u_stamp == self.stamp),
                                           ("disturbance", self.stamp in self.disturbances)) if not here]
        if not missing or (self.k >= self.last_k and ("control_input" not in missing or self.final_answered)):
            return
        now = time.monotonic()
        timeout = self.settings["controller_timeout"]
        waited = now - self.sample_since
        gone = self.gone_inputs(missing, now) if self.stepped else []
        if gone:
            reason = (f"lockstep: no {' and no '.join(gone)} for sample t = {self.k * self.h:g} s, and no "
                      f"publisher of it matched for controller_timeout {timeout} s (its node is gone): "
                      f"experiment stopped")
            self.node.get_logger().error(reason)
            self.diagnostics.report(Diagnostics.ERROR, reason)
            self.node.exit_code = EXIT_INPUT_GONE
            return
        if waited > timeout and self.diagnostics.level == Diagnostics.OK:
            slow = (f" for {waited:.3g} s: its publisher is matched (a slow node, not a gone one)" if self.stepped
                    else "")
            self.diagnostics.report(Diagnostics.WARN,
                                    f"waiting for {' and '.join(missing)} of sample t = {self.k * self.h:g} s{slow}")
        if now - self.published_at > self.settings["retry_interval"]:
            self.diagnostics.count("republished_samples")
            self.publish_sample()

    def gone_inputs(self, missing: list[str], now: float) -> list[str]:
        """Return the missing inputs whose subscription has had no matched publisher for controller_timeout."""
        gone = []
        for name in missing:
            if self.inputs[name].get_publisher_count():
                self.unmatched_since.pop(name, None)
            elif now - self.unmatched_since.setdefault(name, now) > self.settings["controller_timeout"]:
                gone.append(name)
        return gone
