"""
relay_autotuner node: relay autotuning of the running loop, then PID control without a bump.

Started in the controller's place (same topics: subscribes `temperature` and `setpoint`, publishes the
saturated u on `control_input`, samples paired by sample_pairing.SamplePairing as in the controller node),
it drives the loop with the relay of reactor_control.laws.relay (u = bias ± amplitude with hysteresis),
records the limit cycle, and once `cycles` cycles after the start-up switches are in, measures Ku = 4d/(πa) and Pu
(measure_limit_cycle), computes PID gains by the Tyreus-Luyben `rule` (tyreus_luyben) and hands the loop
to a reactor_control.laws.controllers.Controller with those gains, started by Controller.track from the last
relay output, so u continues without a jump. The result is on `diagnostics` (message "tuned: Ku=… Pu=…
rule=… kp=… ki=… kd=…") and in the log. relay.py documents what Ku and Pu mean on this delay-free plant.
"""
from __future__ import annotations

import gc
import math

from sensor_msgs.msg import JointState, Temperature

from reactor_control.laws.controllers import Controller, Gains, load_compiled
from reactor_sim.nodes.sample_pairing import SamplePairing
from reactor_control.laws.relay import (START_UP_SWITCHES, Relay, RelayError, measure_limit_cycle, tyreus_luyben,
                                        upward_switches)
from reactor_control.loop import interface
from reactor_sim.plant.model import ReactorParameters, steady_input
from reactor_sim.ros.diagnostics import Diagnostics
from reactor_sim.ros.node_runtime import run_node
from reactor_sim.ros.parameters import TableNode, declare
from reactor_sim.ros.qos import SAMPLE_QOS
from reactor_sim.ros.stamps import sample_time, set_stamp


class RelayAutotunerNode(SamplePairing, TableNode):
    NODE_NAME = "relay_autotuner"

    def __init__(self):
        super().__init__(self.NODE_NAME)
        self.exit_code = None
        declare(self, interface.RELAY_AUTOTUNER)

        def value(name):
            return self.get_parameter(name).value

        self.h = value("h")
        self.init_pairing(value("lockstep"), value("h"))
        self.amplitude = value("amplitude")
        self.hysteresis = value("hysteresis")
        self.bias = value("bias")
        self.cycles = value("cycles")
        self.rule = value("rule")
        self.relay = None
        self.controller = None
        load_compiled()          # the PID after the handover must not stall on a compile
        gc.freeze()              # numba's many long-lived objects: out of every GC pass, and of the exit's
        self.result = None
        self.t, self.y_log, self.u_log = [], [], []
        self.control_msg = JointState(name=["u"], position=[0.0])
        self.control_pub = self.create_publisher(JointState, "control_input", SAMPLE_QOS)
        self.diagnostics = Diagnostics(self)
        self.diagnostics.report(Diagnostics.OK, "relay: waiting for the first sample")
        self.diagnostics.create_subscription(Temperature, "temperature", self.on_temperature, SAMPLE_QOS)
        self.diagnostics.create_subscription(Temperature, "setpoint", self.on_setpoint, SAMPLE_QOS)

    def compute_u(self, ys: float, y: float) -> float:
        """Return the relay's u until the handover (tried after every relay sample), the tuned PID's after it."""
        if self.controller is not None:
            return float(self.controller.update(ys, y).u)
        u = self.relay_sample(ys, y)
        if self.result is None:
            self.try_handover(u, ys, y)
        return u

    def relay_sample(self, ys: float, y: float) -> float:
        if self.relay is None:
            bias = float(steady_input(ys, ReactorParameters())) if math.isnan(self.bias) else self.bias
            try:
                self.relay = Relay(self.amplitude, self.hysteresis, bias)
            except RelayError as error:
                held = min(max(bias, 0.0), 1.0)
                self.fail(str(error), held)
                return held
            self.diagnostics.report(Diagnostics.OK, f"relay: u = {bias:.4g} ± {self.amplitude:g}, "
                                                    f"ε = {self.hysteresis:g} degC")
        u = self.relay.update(ys, y)
        self.t.append(sample_time(self.y_stamp, self.h))
        self.y_log.append(y)
        self.u_log.append(u)
        return u

    def try_handover(self, u: float, ys: float, y: float) -> None:
        """After enough cycles: Ku, Pu → gains → PID from the last relay output u (bumpless)."""
        if self.relay is None or len(upward_switches(self.u_log)) < START_UP_SWITCHES + self.cycles + 1:
            return
        try:
            ku, pu, a, cycles = measure_limit_cycle(self.t, self.y_log, self.u_log, self.amplitude)
            gains = tyreus_luyben(ku, pu, self.rule)
            self.controller = Controller("pid", Gains(**gains), self.h)
        except (RelayError, ValueError) as error:
            self.fail(str(error), u)
            return
        self.controller.track(u, ys, y)
        self.result = {"ku": ku, "pu": pu, "a": a, "cycles": cycles, **gains}
        message = (f"tuned: Ku={ku!r} Pu={pu!r} a={a!r} rule={self.rule} kp={gains['kp']!r} ki={gains['ki']!r} "
                   f"kd={gains['kd']!r}; PID in control from t={self.t[-1]!r}")
        self.get_logger().info(message)
        self.diagnostics.report(Diagnostics.OK, message)

    def fail(self, reason: str, u: float) -> None:
        self.get_logger().error(f"relay autotuning failed: {reason}; holding u = {u}")
        self.diagnostics.report(Diagnostics.ERROR, f"relay autotuning failed: {reason}")
        self.result = {"error": reason}

    def publish(self, stamp: int) -> None:
        set_stamp(self.control_msg.header.stamp, stamp)
        self.control_msg.position[0] = self.u
        self.control_pub.publish(self.control_msg)


def main(args=None) -> int:
    return run_node(RelayAutotunerNode, args)
