"""
cascade node: the outer loop on the product (reactor_control.laws.cascade) in the setpoint node's place.

Subscribes `concentrations` (from the plant, [C_A, C_B]); the analyser takes C_B every `analyser_period` s,
its reading (with `analyser_noise`, seeded) arrives `analyser_delay` s later; publishes on `setpoint` the
feedforward profile T*(t) (the setpoint node's profile parameters, e.g. the `table` of `reactor-sim optimize
--cascade-out`) plus the trim ΔT of the outer law, stamped with the concentrations sample it answers. The
TDOF-NPID controller node is the inner loop, unchanged. Lockstep and real time alike: one setpoint per
concentrations sample (a repeated sample gets the value already sent).

Parameters: the profile's (live, as on the setpoint node), `gain`, `max_trim`, `analyser_noise` (live,
validated by the core's check_cascade_settings; a refusal names the reason), `product_reference` (flattened [t0, C_B0,
...]), `analyser_period`, `analyser_delay`, `seed` (read-only).
"""
from __future__ import annotations

import dataclasses
import math

from sensor_msgs.msg import JointState, Temperature

from reactor_control.laws.cascade import CascadeSettings, ProductTrim
from reactor_control.loop import interface
from reactor_control.loop.node_defaults import SETPOINT_FIELDS
from reactor_sim.plant.profiles import SETPOINT_PROFILES
from reactor_sim.sample_grid import sample_of_stamp
from reactor_sim.ros.diagnostics import WARN_THROTTLE_S
from reactor_sim.ros.node_runtime import NodeStartError, run_node
from reactor_sim.ros.parameters import ACCEPTED, rejected
from reactor_sim.ros.profile_node import ProfileNode
from reactor_sim.ros.qos import SAMPLE_QOS
from reactor_sim.ros.stamps import NANOSECONDS, sample_time, stamp_ns

#: the outer loop's settings as parameters (besides product_reference); LIVE: those changeable at run time
OWN = tuple(entry.name for entry in interface.CASCADE
            if entry.name in CascadeSettings.field_names() and entry.name != "product_reference")
LIVE = tuple(name for name in OWN if not interface.parameter("cascade", name).read_only)
C_B_INDEX = 1


class CascadeNode(ProfileNode):
    NODE_NAME = "cascade"
    KINDS = SETPOINT_PROFILES
    FIELDS = SETPOINT_FIELDS
    TOPIC = "setpoint"

    def __init__(self):
        super().__init__()
        flat = self.get_parameter_or("product_reference").value
        if flat is None or len(flat) % 2 or not flat:
            raise NodeStartError(f"product_reference={flat!r}: expected pairs [t0, C_B0, t1, C_B1, ...]")
        values = {name: self.get_parameter(name).value for name in OWN}
        try:
            settings = CascadeSettings(product_reference=[[flat[i], flat[i + 1]] for i in range(0, len(flat), 2)],
                                       **values)
            self.outer = ProductTrim(settings, self.h)
        except ValueError as error:
            raise NodeStartError(str(error)) from None
        self.diagnostics.create_subscription(JointState, "concentrations", self.on_concentrations, SAMPLE_QOS)

    def make_message(self):
        return Temperature()

    def set_value(self, value: float) -> None:
        self.msg.temperature = value

    def on_clock(self, msg) -> None:
        """
        Take a /clock tick to the node's clock: the setpoint answers concentrations, not /clock.

        The tick has set the node's clock.
        """

    def on_timer(self) -> None:
        """Real time too publishes one setpoint per concentrations sample."""

    def on_concentrations(self, msg) -> None:
        ns = stamp_ns(msg.header.stamp)
        k = sample_of_stamp(ns, self.h)
        if k is None or k < 0:
            self.diagnostics.count("rejected_off_grid_concentrations")
            return
        if k in self.sent:
            self.publish(ns, self.sent[k])
            return
        c_b = msg.position[C_B_INDEX] if len(msg.position) > C_B_INDEX else math.nan
        if not math.isfinite(c_b):
            self.diagnostics.count("rejected_nonfinite_concentrations")
            self.get_logger().warn(f"non-finite C_B {c_b!r} at t = {ns / NANOSECONDS:g} s: the trim is held",
                                   throttle_duration_sec=WARN_THROTTLE_S)
            trim = self.outer.trim
        else:
            trim = self.outer.update(k, c_b)
        self.sent[k] = self.publish(ns, float(self.profile(sample_time(ns, self.h))) + trim)
        self.sent.pop(k - 2, None)

    def on_set_parameters(self, parameters):
        own = {p.name: p.value for p in parameters if p.name in LIVE}
        if own:
            try:
                settings = dataclasses.replace(self.outer.settings, **own)
            except ValueError as error:
                name = next(iter(own))
                return rejected(name, own[name], str(error))
        rest = [p for p in parameters if p.name not in LIVE]
        if rest:
            result = super().on_set_parameters(rest)
            if not result.successful:
                return result
        if own:
            self.outer.configure(settings)
        return ACCEPTED


def main(args=None) -> int:
    return run_node(CascadeNode, args)
