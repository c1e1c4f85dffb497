"""
nmpc node: the yield NMPC (reactor_control.laws.nmpc.YieldNMPC) in the controller's place.

Subscribes `temperature` and `concentrations` (the full state [C_A, C_B, T] of the plant); for each sample
stamp with both, publishes u on `control_input` and [solve_time, iterations, fallbacks, u] on
`controller_state`, stamped with that sample. Every `period` s of sim time it solves (shrinking horizon to
`batch_end`), in between it holds the last move. Lockstep: a repeated sample gets the u already sent. A
solver failure or a solve cut off by `max_iterations` / `max_solve_time` never stops the node: the last
good plan's move (or `safe_u`) is applied, counted on diagnostics (`solver_fallbacks`) and warned about.

Parameters: `period`, `batch_end`, `t_max`, `rate_limit`, `max_iterations`, `max_solve_time` and the model's
constants (as the plant's: `arrhenius_unit`, `a10` ... `beta2`) are read-only (the NLP is built at start);
`safe_u` is live, in [0, 1].
"""
from __future__ import annotations

import dataclasses
import math

from sensor_msgs.msg import JointState, Temperature

from reactor_control.laws.nmpc import NMPCSettings, YieldNMPC
from reactor_control.loop import interface
from reactor_sim.plant.model import ReactorParameters
from reactor_sim.sample_grid import sample_of_stamp, whole_samples
from reactor_sim.ros.diagnostics import WARN_THROTTLE_S, Diagnostics
from reactor_sim.ros.node_runtime import NodeStartError, run_node
from reactor_sim.ros.parameters import ACCEPTED, TableNode, declare, rejected
from reactor_sim.ros.qos import SAMPLE_QOS
from reactor_sim.ros.stamps import sample_stamp_ns, set_stamp, stamp_ns

STATE_NAMES = ["solve_time", "iterations", "fallbacks", "u"]
#: the NMPCSettings fields that are node parameters (batch_end included)
SETTINGS = tuple(entry.name for entry in interface.NMPC if entry.name in NMPCSettings.__dataclass_fields__)


class NMPCNode(TableNode):
    NODE_NAME = "nmpc"

    def __init__(self):
        super().__init__(self.NODE_NAME)
        self.exit_code = None
        declare(self, interface.NMPC)

        def value(name):
            return self.get_parameter(name).value

        try:
            settings = NMPCSettings(**{name: value(name) for name in SETTINGS})
            params = ReactorParameters(**{name: value(name) for name in ReactorParameters.field_names()})
            self.h = value("h")
            self.period = whole_samples(settings.period, self.h, "period")
            if self.period < 1:
                raise ValueError(f"period: expected at least one sample h = {self.h}, got {settings.period}")
        except ValueError as error:
            raise NodeStartError(str(error)) from None
        self.get_logger().info("building the NMPC problem")
        self.controller = YieldNMPC(params, settings)
        self.u = value("initial_output")
        self.temperatures: dict[int, float] = {}
        self.concentrations: dict[int, tuple] = {}
        self.sent: dict[int, float] = {}
        self.control_msg = JointState(name=["u"], position=[0.0])
        self.state_msg = JointState(name=STATE_NAMES, position=[0.0] * len(STATE_NAMES))
        self.diagnostics = Diagnostics(self)
        self.control_pub = self.diagnostics.create_publisher(JointState, "control_input", SAMPLE_QOS)
        self.state_pub = self.diagnostics.create_publisher(JointState, "controller_state", SAMPLE_QOS)
        self.diagnostics.create_subscription(Temperature, "temperature", self.on_temperature, SAMPLE_QOS)
        self.diagnostics.create_subscription(JointState, "concentrations", self.on_concentrations, SAMPLE_QOS)
        self.add_on_set_parameters_callback(self.on_set_parameters)

    def sample(self, stamp) -> int | None:
        ns = stamp_ns(stamp)
        k = sample_of_stamp(ns, self.h)
        if k is None or k < 0:
            self.diagnostics.count("rejected_off_grid_samples")
            return None
        return k

    def on_temperature(self, msg) -> None:
        k = self.sample(msg.header.stamp)
        if k is not None:
            self.temperatures[k] = msg.temperature
            self.answer(k)

    def on_concentrations(self, msg) -> None:
        k = self.sample(msg.header.stamp)
        if k is not None and len(msg.position) >= 2:
            self.concentrations[k] = (msg.position[0], msg.position[1])
            self.answer(k)

    def answer(self, k: int) -> None:
        if k in self.sent:
            if k in self.temperatures and k in self.concentrations:
                self.publish(k, self.sent[k])
                self.temperatures.pop(k), self.concentrations.pop(k)
            return
        if k not in self.temperatures or k not in self.concentrations:
            return
        c_a, c_b = self.concentrations.pop(k)
        x = (c_a, c_b, self.temperatures.pop(k))
        if not all(math.isfinite(v) for v in x):
            self.diagnostics.count("rejected_nonfinite_states")
            self.get_logger().warn(f"non-finite state {x} at sample {k}: u = {self.u} held",
                                   throttle_duration_sec=WARN_THROTTLE_S)
        elif k % self.period == 0:
            self.u = self.controller.move(k * self.h, x, self.u)
            record = self.controller.diagnostics.solves[-1]
            self.diagnostics.count("solves")
            position = self.state_msg.position
            position[0], position[1] = record.solve_time_s, float(record.iterations)
            if record.fallback:
                self.diagnostics.count("solver_fallbacks")
                message = f"NMPC solve at t = {k * self.h:g} s failed ({record.status}): fallback u = {record.u:g}"
                self.diagnostics.report(Diagnostics.WARN, message)     # at once: the runner reports the count
                self.get_logger().warn(message, throttle_duration_sec=WARN_THROTTLE_S)
            position[2] = float(self.controller.diagnostics.failures)
        self.sent[k] = self.u
        self.sent.pop(k - 2, None)
        self.publish(k, self.u)

    def publish(self, k: int, u: float) -> None:
        ns = sample_stamp_ns(k, self.h)
        self.control_msg.position[0] = u
        set_stamp(self.control_msg.header.stamp, ns)
        self.control_pub.publish(self.control_msg)
        self.state_msg.position[3] = u
        set_stamp(self.state_msg.header.stamp, ns)
        self.state_pub.publish(self.state_msg)

    def on_set_parameters(self, parameters):
        changes = {p.name: p.value for p in parameters}
        for name, new in changes.items():
            if name != "safe_u":
                return rejected(name, new, "cannot be changed while the node runs (the NLP is built at start)")
        try:
            settings = dataclasses.replace(self.controller.settings, **changes)
        except ValueError as error:
            return rejected("safe_u", changes["safe_u"], str(error))
        self.controller.settings = settings
        return ACCEPTED


def main(args=None) -> int:
    return run_node(NMPCNode, args)
