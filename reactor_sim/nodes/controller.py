"""
controller node: ROS parameters around one reactor_control.laws.controllers.Controller (thesis ch. 4).

Subscribes `temperature` and `setpoint`; publishes the saturated u on `control_input` and
[e, p, i, d, u_raw, u] on `controller_state`, both stamped with the temperature sample they answer.
The node holds no control law: every sample goes through Controller.update, every gain or type change
through Controller.configure (bumpless), every check through gain_errors / configure.

Samples are paired as sample_pairing.SamplePairing does (lockstep: temperature and setpoint of one
stamp; a non-finite input never reaches the controller); no sample is answered before the publishers have
matched min_readers, nor while hold_output is true (the runner holds a restarted node until its own readers
have matched the new publishers). `~/reset` (std_srvs/Trigger) forgets the controller's state: the next
sample starts it afresh from initial_output, as the first sample after start does; so does a jump back of
the sample stamps (the plant reset).
"""
from __future__ import annotations

import gc
import math

from sensor_msgs.msg import JointState, Temperature
from std_srvs.srv import Trigger

from reactor_control.laws.controllers import Controller, Gains, gain_errors, load_compiled
from reactor_sim.nodes.sample_pairing import SamplePairing
from reactor_control.loop import interface
from reactor_sim.ros.diagnostics import Diagnostics
from reactor_sim.ros.node_runtime import NodeStartError, run_node
from reactor_sim.ros.parameters import ACCEPTED, RCLPY_PARAMETERS, TableNode, declare, rejected
from reactor_sim.ros.qos import SAMPLE_QOS
from reactor_sim.ros.sim_time import use_sim_time_by_default
from reactor_sim.ros.stamps import set_stamp

STATE_NAMES = ["e", "p", "i", "d", "u_raw", "u"]


class ControllerNode(SamplePairing, TableNode):
    NODE_NAME = "controller"

    def __init__(self):
        super().__init__(self.NODE_NAME)
        self.exit_code = None
        declare(self, interface.CONTROLLER)

        use_sim_time_by_default(self)

        def value(name):
            return self.get_parameter(name).value

        try:
            self.controller = Controller(value("controller_type"), self._gains({}), value("h"),
                                         derivative_filter=value("derivative_filter"),
                                         anti_windup=value("anti_windup"))
        except ValueError as error:
            raise NodeStartError(str(error)) from None
        load_compiled()          # the compiled law (or its cache) now, not at the first sample
        gc.freeze()              # numba's many long-lived objects: out of every GC pass, and of the exit's
        self.initial_output = value("initial_output")
        self.init_pairing(value("lockstep"), value("h"))
        self.hold_output = value("hold_output")
        self.min_readers = list(value("min_readers"))
        if len(self.min_readers) != 2:
            raise NodeStartError(f"min_readers={self.min_readers!r}: expected [control_input, controller_state]")

        self.control_msg = JointState(name=["u"], position=[0.0])
        self.state_msg = JointState(name=STATE_NAMES, position=[0.0] * len(STATE_NAMES))
        self.state_msg.header.stamp = self.control_msg.header.stamp   # one Time object, set in place per sample
        self.diagnostics = Diagnostics(self)
        self.control_pub = self.diagnostics.create_publisher(JointState, "control_input", SAMPLE_QOS)
        self.state_pub = self.diagnostics.create_publisher(JointState, "controller_state", SAMPLE_QOS)
        self.diagnostics.create_subscription(Temperature, "temperature", self.on_temperature, SAMPLE_QOS)
        self.diagnostics.create_subscription(Temperature, "setpoint", self.on_setpoint, SAMPLE_QOS)
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self.add_post_set_parameters_callback(self.on_parameters_set)
        self.create_service(Trigger, "~/reset", self.on_reset)

    def on_reset(self, request, response):
        self.restart()
        response.success, response.message = True, "controller state cleared: the next sample starts it afresh"
        return response

    def restart(self) -> None:
        """Forget the state: the next sample starts the controller from initial_output (as after start)."""
        self.init_pairing(self.lockstep, self.pairing_h)
        self.controller.last = None

    def _gains(self, changes: dict) -> Gains:
        return Gains(**{name: float(changes.get(name, self.get_parameter(name).value))
                        for name in Gains.field_names()})

    def on_set_parameters(self, parameters):
        """Validate a change as a whole; apply it through Controller.configure or keep the old config."""
        changes = {p.name: p.value for p in parameters}
        if set(changes) == {"hold_output"}:
            self.hold_output = changes["hold_output"]
            return ACCEPTED
        for name, new in changes.items():
            if name not in Gains.field_names() and name not in ("controller_type", "initial_output", "hold_output",
                                                                *RCLPY_PARAMETERS):
                return rejected(name, new, "cannot be changed while the node runs")
        gains = self._gains(changes)
        for error in gain_errors(gains):
            name = error.split()[0]
            return rejected(name, changes.get(name, getattr(gains, name)), error)
        try:
            self.controller.configure(changes.get("controller_type", self.controller.controller_type), gains)
        except ValueError as error:
            return rejected(", ".join(changes), list(changes.values()), str(error))
        self.initial_output = changes.get("initial_output", self.initial_output)
        self.hold_output = changes.get("hold_output", self.hold_output)
        return ACCEPTED

    def on_parameters_set(self, parameters) -> None:
        """Answer the sample held meanwhile as soon as a hold is released."""
        if any(p.name == "hold_output" for p in parameters) and not self.hold_output:
            self.answer()

    def ready_to_answer(self) -> bool:
        """Whether the node is not held and control_input and controller_state have matched min_readers."""
        if self.hold_output:
            return False
        if self.min_readers and (self.control_pub.get_subscription_count() < self.min_readers[0]
                                 or self.state_pub.get_subscription_count() < self.min_readers[1]):
            return False
        self.min_readers = []
        return True

    def compute_u(self, ys: float, y: float) -> float:
        """Controller.update for (ys, y), its terms kept for controller_state; the first sample starts it."""
        if self.controller.last is None and self.get_parameter("track_output").value:
            before = self.get_parameter("initial_setpoint").value
            self.controller.track(self.initial_output, ys if math.isnan(before) else before, y)
        elif self.controller.last is None:
            self.controller.reset(ys, y, integral=self.initial_output)
        out = self.controller.update(ys, y)
        position = self.state_msg.position
        position[0], position[1], position[2], position[3], position[4], position[5] = out
        return out.u

    def publish(self, stamp: int) -> None:
        set_stamp(self.control_msg.header.stamp, stamp)      # state_msg shares this stamp (__init__)
        self.control_msg.position[0] = self.u
        self.control_pub.publish(self.control_msg)
        if self.state_pub.get_subscription_count():   # built only for a reader (rclpy's conversion is the cost)
            self.state_pub.publish(self.state_msg)


def main(args=None) -> int:
    return run_node(ControllerNode, args)
