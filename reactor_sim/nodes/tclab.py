"""
tclab node: the Temperature Control Lab (hardware or its emulator) in the plant's place.

A thin wrapper of reactor_sim.plant.tclab_plant.Lab with the plant's topics: publishes T1 on `temperature`
(and on `true_temperature`: the lab has no other truth than its reading) and `/clock` (lab time); takes
heater 1 = 100·u from `control_input` and heater 2 = 100·d from `disturbance`. Lockstep (the emulator only):
the protocol of docs/architecture.md, as the plant node runs it: sample k is published, and the lab runs to
t_(k+1) only with the control_input and disturbance stamped t_k; re-published after retry_interval, the run
stopped (ERROR, exit 3) when control_input stays missing for controller_timeout. Real time (the hardware, or
the emulator at `speedup`): every h/speedup wall seconds the heaters take the latest u and d and T1 is read
and published; a controller silent for controller_timeout gets failsafe_u.

Safety: T1 above safety_limit turns both heaters off and raises an ERROR alarm (`running` false, then true,
re-arms it); `running := false` turns them off too, and so do end_time and the node's end. Bad inputs are
refused as the plant refuses them (a misnamed or non-finite JointState is counted and ignored, u outside [0, 1]
clamped).
"""
from __future__ import annotations

import math
import time

from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState, Temperature

from reactor_control.loop import interface
from reactor_sim.plant.model import U_MAX, U_MIN
from reactor_sim.plant.tclab_plant import Lab, LabError, LabSettings
from reactor_sim.sample_grid import sample_count
from reactor_sim.ros.diagnostics import WARN_THROTTLE_S, Diagnostics
from reactor_sim.ros.node_runtime import NodeStartError, run_node
from reactor_sim.ros.parameters import ACCEPTED, RCLPY_PARAMETERS, TableNode, declare, rejected
from reactor_sim.ros.qos import CLOCK_QOS, SAMPLE_QOS
from reactor_sim.ros.sim_time import feed_sim_time, use_sim_time_by_default, wall_timer
from reactor_sim.ros.stamps import in_lookahead_window, sample_stamp_ns, set_stamp, stamp_ns

EXIT_CONTROLLER_SILENT = 3
#: header.frame_id of the lab's samples: its thermistor T1
FRAME_ID = "tclab_t1"


class TCLabNode(TableNode):
    NODE_NAME = "tclab"

    def __init__(self):
        super().__init__(self.NODE_NAME)
        self.exit_code = None
        self.lab = None
        declare(self, interface.TCLAB)
        use_sim_time_by_default(self, clock_in_hand=True)

        def value(name):
            return self.get_parameter(name).value

        self.h = value("h")
        self.lockstep = value("lockstep")
        self.clock_interval = value("clock_interval")
        lab_settings = LabSettings(hardware=value("hardware"), port=value("port"), speedup=value("speedup"),
                                   ambient=value("ambient"), seed=value("seed"))
        try:
            self.lab = Lab(lab_settings, self.lockstep)
        except LabError as error:
            raise NodeStartError(str(error)) from None
        self.wall_period = self.h / lab_settings.speedup
        self.settings = {entry.name: value(entry.name) for entry in interface.TCLAB if not entry.read_only}
        self.k = 0
        self.stamp = -1
        self.reading = self.lab.temperature()
        self.u, self.u_stamp, self.d = None, -1, 0.0
        self.disturbances: dict[int, float] = {}
        self.stopped = self.failsafe = self.stepped = False
        self.published_at = self.sample_since = 0.0
        self.last_u_wall = time.monotonic()

        self.clock_msg = Clock()
        self.temperature_msg = Temperature()
        self.temperature_msg.header.frame_id = FRAME_ID
        self.diagnostics = Diagnostics(self)
        self.clock_pub = self.diagnostics.create_publisher(Clock, "/clock", CLOCK_QOS)
        self.temperature_pub = self.diagnostics.create_publisher(Temperature, "temperature", SAMPLE_QOS)
        self.true_temperature_pub = self.diagnostics.create_publisher(Temperature, "true_temperature", SAMPLE_QOS)
        self.create_subscription(JointState, "control_input", self.on_control_input, SAMPLE_QOS)
        self.create_subscription(JointState, "disturbance", self.on_disturbance, SAMPLE_QOS)
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self.step_timer = None
        self.watchdog = wall_timer(self, min(0.05, self.settings["retry_interval"]), self.on_watchdog)
        if self.settings["running"]:
            self.start()

    @property
    def last_k(self) -> float:
        end = self.settings["end_time"]
        return math.inf if math.isinf(end) else sample_count(end, self.h)

    def on_set_parameters(self, parameters):
        """Apply a change of a live setting (its table entry checked it); running := false turns the heaters off."""
        changes = {}
        for parameter in parameters:
            if parameter.name in RCLPY_PARAMETERS:
                continue
            if parameter.name not in self.settings:
                return rejected(parameter.name, parameter.value, "cannot be changed while the node runs")
            changes[parameter.name] = parameter.value
        was_running = self.settings["running"]
        self.settings.update(changes)
        if not self.settings["running"]:
            self.lab.heat(0.0, 0.0)
        elif not was_running:
            if self.stopped:                 # re-armed after an alarm: the next reading is checked again
                self.stopped = False
                self.diagnostics.report(Diagnostics.OK, "re-armed")
            self.start()
        return ACCEPTED

    def start(self) -> None:
        """Lockstep: publish the current sample (or step if it was answered while paused); real time: the timer."""
        self.last_u_wall = self.sample_since = time.monotonic()
        if self.lockstep:
            if self.published_at:
                self.try_step()
            else:
                self.publish_sample()
        elif self.step_timer is None:
            self.step_timer = wall_timer(self, self.wall_period, self.on_tick)
            self.on_tick()

    def publish_sample(self) -> None:
        """
        T1 of sample k on temperature and true_temperature, stamped t_k.

        /clock = t_k (lockstep: every clock_interval-th sample, a re-published one and the last).
        """
        stamp = sample_stamp_ns(self.k, self.h)
        republished = stamp == self.stamp
        if not republished:
            self.sample_since = time.monotonic()
        self.stamp = stamp
        set_stamp(self.temperature_msg.header.stamp, stamp)
        self.temperature_msg.temperature = self.reading
        self.temperature_pub.publish(self.temperature_msg)
        self.true_temperature_pub.publish(self.temperature_msg)
        set_stamp(self.clock_msg.clock, stamp)
        if not self.lockstep or republished or self.k % self.clock_interval == 0 or self.k >= self.last_k:
            self.clock_pub.publish(self.clock_msg)
        feed_sim_time(self, self.clock_msg)
        self.published_at = time.monotonic()

    def joint_value(self, msg: JointState, name: str, topic: str) -> float | None:
        """Return the one finite value of a JointState named [name] (or unnamed); None (counted, warned) otherwise."""
        if msg.name and list(msg.name) != [name]:
            self.diagnostics.count(f"rejected_{topic}_misnamed")
            self.get_logger().warn(f"{topic} named {list(msg.name)}, expected [{name!r}]: ignored",
                                   throttle_duration_sec=WARN_THROTTLE_S)
            return None
        value = msg.position[0] if len(msg.position) == 1 else math.nan
        if not math.isfinite(value):
            self.diagnostics.count(f"rejected_{topic}_nonfinite")
            self.get_logger().warn(f"{topic} {list(msg.position)} is not one finite value: ignored",
                                   throttle_duration_sec=WARN_THROTTLE_S)
            return None
        if not U_MIN <= value <= U_MAX:
            self.diagnostics.count(f"clamped_{topic}")
            value = min(max(value, U_MIN), U_MAX)
        return value

    def on_control_input(self, msg: JointState) -> None:
        u = self.joint_value(msg, "u", "control_input")
        if u is None:
            return
        self.u, self.u_stamp = u, stamp_ns(msg.header.stamp)
        self.last_u_wall = time.monotonic()
        if self.failsafe:
            self.failsafe = False
            self.diagnostics.report(Diagnostics.OK, "control_input is back")
        if self.lockstep:
            self.try_step()

    def on_disturbance(self, msg: JointState) -> None:
        d = self.joint_value(msg, "d", "disturbance")
        if d is None:
            return
        self.d = d
        if self.lockstep:
            stamp = stamp_ns(msg.header.stamp)
            if in_lookahead_window(stamp, self.stamp, self.h):
                self.disturbances[stamp] = d
            if stamp == self.stamp:
                self.try_step()

    def try_step(self) -> None:
        """Lockstep: heaters at u_k, d_k, the lab to t_(k+1), its reading published."""
        if (self.u_stamp == self.stamp and self.stamp in self.disturbances and self.settings["running"]
                and not self.stopped and self.k < self.last_k):
            d = self.disturbances.pop(self.stamp)
            for stamp in [s for s in self.disturbances if s < self.stamp]:
                del self.disturbances[stamp]
            self.lab.heat(self.u, d)
            self.lab.advance_to((self.k + 1) * self.h)
            self.next_sample()

    def on_tick(self) -> None:
        """Real time: the heaters at the latest u (fail-safe u if the controller is silent) and d, then T1."""
        if not self.settings["running"] or self.stopped or (self.published_at and self.k >= self.last_k):
            return
        silent = time.monotonic() - self.last_u_wall > self.settings["controller_timeout"]
        if silent and not self.failsafe:
            self.failsafe = True
            reason = (f"no control_input for {self.settings['controller_timeout']} s: fail-safe u = "
                      f"{self.settings['failsafe_u']}")
            self.get_logger().warn(reason)
            self.diagnostics.count("failsafe_engaged")
            self.diagnostics.report(Diagnostics.WARN, reason)
        u = self.settings["failsafe_u"] if self.failsafe or self.u is None else self.u
        self.lab.heat(u, self.d)
        if self.published_at:
            self.next_sample()
        else:
            self.publish_sample()

    def next_sample(self) -> None:
        """Read T1 for sample k+1; above safety_limit: heaters off and an alarm, else publish it."""
        self.k += 1
        self.stepped = True
        self.reading = self.lab.temperature()
        if not self.reading <= self.settings["safety_limit"]:
            self.lab.heat(0.0, 0.0)
            self.stopped = True
            reason = (f"T1 = {self.reading} °C at t = {self.k * self.h:g} s beyond safety_limit "
                      f"{self.settings['safety_limit']} °C: heaters off")
            self.get_logger().error(reason)
            self.diagnostics.report(Diagnostics.ERROR, reason)
        self.publish_sample()
        if self.k == self.last_k:
            self.lab.heat(0.0, 0.0)
            self.diagnostics.report(Diagnostics.OK, f"end_time {self.settings['end_time']:g} s reached: heaters off")

    def on_watchdog(self) -> None:
        """Lockstep: re-publish an unanswered sample; stop with an error when control_input stays silent."""
        if not self.lockstep or not self.settings["running"] or self.stopped or self.exit_code is not None:
            return
        missing = [name for name, here in (("control_input", self.u_stamp == self.stamp),
                                           ("disturbance", self.stamp in self.disturbances)) if not here]
        if not missing or self.k >= self.last_k:
            return
        now = time.monotonic()
        if self.stepped and now - self.sample_since > self.settings["controller_timeout"]:
            reason = (f"lockstep: no {' and no '.join(missing)} for sample t = {self.k * self.h:g} s within "
                      f"controller_timeout {self.settings['controller_timeout']} s: experiment stopped")
            self.get_logger().error(reason)
            self.diagnostics.report(Diagnostics.ERROR, reason)
            self.exit_code = EXIT_CONTROLLER_SILENT
        elif now - self.published_at > self.settings["retry_interval"]:
            self.diagnostics.count("republished_samples")
            self.publish_sample()

    def destroy_node(self):
        if self.lab is not None:
            self.lab.close()          # both heaters off
            self.lab = None
        return super().destroy_node()


def main(args=None) -> int:
    return run_node(TCLabNode, args)
