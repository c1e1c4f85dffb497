"""
tclab node: the Temperature Control Lab (hardware or its emulator) in the plant's place.

A thin wrapper of reactor_sim.plant.tclab_plant.Lab with the plant's topics and parts: publishes T1 on
`temperature` (and on `true_temperature`: the lab has no other truth than its reading) and `/clock` (lab
time); takes heater 1 = 100·u from `control_input` and heater 2 = 100·d from `disturbance`. Lockstep (the
emulator only): the protocol of docs/architecture.md as the plant node runs it (reactor_sim.ros.lockstep):
sample k is published, and the lab runs to t_(k+1) only with the control_input and disturbance stamped t_k;
re-published after retry_interval; a slow node is waited for, and the run stops (ERROR, exit 3) when a missing
input has had no matched publisher for controller_timeout. Real time (the hardware, or the emulator at
`speedup`): every h/speedup wall seconds the heaters take the latest u and d and T1 is read and published; a
controller silent for controller_timeout gets failsafe_u (reactor_sim.ros.failsafe).

Safety: T1 above safety_limit turns both heaters off and raises an ERROR alarm (`running` false, then true,
re-arms it); `running := false` turns them off too, and so do end_time and the node's end. Bad inputs are
refused by the plant's rule (reactor_sim.plant.inputs: a misnamed or non-finite JointState is counted and
ignored), u and d outside [0, 1] clamped.
"""
from __future__ import annotations

from sensor_msgs.msg import JointState, Temperature

from reactor_control.loop import interface
from reactor_sim.plant.inputs import CLAMPED, NON_FINITE, check_input
from reactor_sim.plant.model import U_MAX, U_MIN
from reactor_sim.plant.tclab_plant import Lab, LabError, LabSettings
from reactor_sim.ros.diagnostics import WARN_THROTTLE_S, Diagnostics
from reactor_sim.ros.failsafe import RealTimeFailSafe
from reactor_sim.ros.lockstep import Lockstep
from reactor_sim.ros.node_runtime import NodeStartError, run_node
from reactor_sim.ros.parameters import ACCEPTED, TableNode, declare, live_changes
from reactor_sim.ros.qos import SAMPLE_QOS
from reactor_sim.ros.safety import Alarm
from reactor_sim.ros.sim_time import use_sim_time_by_default, wall_timer
from reactor_sim.ros.stamps import set_stamp, stamp_ns

#: header.frame_id of the lab's samples: its thermistor T1
FRAME_ID = "tclab_t1"


class TCLabNode(TableNode):
    """The lab in the plant's place, with the plant's parts (ros.lockstep, ros.failsafe, ros.safety)."""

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
        lockstep = value("lockstep")
        lab_settings = LabSettings(hardware=value("hardware"), port=value("port"), speedup=value("speedup"),
                                   ambient=value("ambient"), seed=value("seed"))
        try:
            self.lab = Lab(lab_settings, lockstep)
        except LabError as error:
            raise NodeStartError(str(error)) from None
        self.wall_period = self.h / lab_settings.speedup
        self.settings = {entry.name: value(entry.name) for entry in interface.TCLAB if not entry.read_only}
        self.reading = self.lab.temperature()

        self.temperature_msg = Temperature()
        self.temperature_msg.header.frame_id = FRAME_ID
        self.diagnostics = Diagnostics(self)
        self.alarm = Alarm(self, self.diagnostics)
        self.failsafe = RealTimeFailSafe(self, self.diagnostics, self.settings)
        self.samples = Lockstep(self, self.diagnostics, self.alarm, self.settings, h=self.h, enabled=lockstep,
                                clock_interval=value("clock_interval"),
                                inputs={"control_input": self.on_control_input, "disturbance": self.on_disturbance},
                                publish_sample=self.publish_sample, step=self.step)
        self.temperature_pub = self.diagnostics.create_publisher(Temperature, "temperature", SAMPLE_QOS)
        self.true_temperature_pub = self.diagnostics.create_publisher(Temperature, "true_temperature", SAMPLE_QOS)
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self.step_timer = None
        self.watchdog = wall_timer(self, min(0.05, self.settings["retry_interval"]), self.samples.watch)
        if self.settings["running"]:
            self.start()

    def on_set_parameters(self, parameters):
        """Apply a change of a live setting (its table entry checked it); running := false turns the heaters off."""
        changes, refusal = live_changes(parameters, self.settings)
        if refusal:
            return refusal
        was_running = self.settings["running"]
        self.settings.update(changes)
        if not self.settings["running"]:
            self.lab.heat(0.0, 0.0)
        elif not was_running:
            self.alarm.rearm("re-armed")    # after an alarm: the next reading is checked again
            self.start()
        return ACCEPTED

    def start(self) -> None:
        """
        Begin (or resume) sampling.

        Lockstep: publish the current sample (or step if it was answered while paused); real time: the
        sampling timer.
        """
        self.failsafe.start()
        if self.samples.enabled:
            self.samples.start()
        elif self.step_timer is None:
            self.step_timer = wall_timer(self, self.wall_period, self.on_tick)
            self.on_tick()

    def publish_sample(self) -> None:
        """T1 of sample k on temperature and true_temperature, stamped t_k; /clock = t_k when it carries a tick."""
        stamp, tick = self.samples.begin_sample()
        set_stamp(self.temperature_msg.header.stamp, stamp)
        self.temperature_msg.temperature = self.reading
        self.temperature_pub.publish(self.temperature_msg)
        self.true_temperature_pub.publish(self.temperature_msg)
        self.samples.publish_clock(stamp, tick)

    def joint_value(self, msg: JointState, name: str, topic: str) -> float | None:
        """
        Return the one finite value of a JointState named [name] (or unnamed), clamped into [0, 1].

        None (counted, warned) for a refused one.
        """
        verdict = check_input(topic, name, msg.name, msg.position, (U_MIN, U_MAX))
        if verdict.kind:
            self.diagnostics.count(verdict.counter(topic))
        if verdict.kind == NON_FINITE:
            self.get_logger().warn(f"{verdict.problem}: ignored", throttle_duration_sec=WARN_THROTTLE_S)
        elif verdict.kind and verdict.kind != CLAMPED:
            self.get_logger().warn(verdict.problem, throttle_duration_sec=WARN_THROTTLE_S)
        return verdict.value

    def on_control_input(self, msg: JointState) -> None:
        u = self.joint_value(msg, "u", "control_input")
        if u is not None:
            self.failsafe.heard()
            self.samples.take_u(u, stamp_ns(msg.header.stamp))

    def on_disturbance(self, msg: JointState) -> None:
        d = self.joint_value(msg, "d", "disturbance")
        if d is not None:
            self.samples.take_d(d, stamp_ns(msg.header.stamp))

    def step(self, u: float, d: float) -> None:
        """Lockstep: heaters at u_k, d_k, the lab to t_(k+1), its reading published."""
        self.lab.heat(u, d)
        self.lab.advance_to((self.samples.k + 1) * self.h)
        self.next_sample()

    def on_tick(self) -> None:
        """Real time: the heaters at the latest u (fail-safe u if the controller is silent) and d, then T1."""
        samples = self.samples
        if not self.settings["running"] or self.alarm.raised or (samples.published_at and samples.k >= samples.last_k):
            return
        self.lab.heat(self.failsafe.u(samples.u), samples.d)
        if samples.published_at:
            self.next_sample()
        else:
            self.publish_sample()

    def next_sample(self) -> None:
        """Read T1 for sample k+1; above safety_limit: heaters off and an alarm, else publish it."""
        self.samples.next_sample()
        self.reading = self.lab.temperature()
        if not self.reading <= self.settings["safety_limit"]:
            self.lab.heat(0.0, 0.0)
            self.alarm.trip(f"T1 = {self.reading} °C at t = {self.samples.k * self.h:g} s beyond safety_limit "
                            f"{self.settings['safety_limit']} °C: heaters off")
        self.publish_sample()
        if self.samples.k == self.samples.last_k:
            self.lab.heat(0.0, 0.0)
            self.diagnostics.report(Diagnostics.OK, f"end_time {self.settings['end_time']:g} s reached: heaters off")

    def destroy_node(self):
        if self.lab is not None:
            self.lab.close()          # both heaters off
            self.lab = None
        return super().destroy_node()


def main(args=None) -> int:
    return run_node(TCLabNode, args)
