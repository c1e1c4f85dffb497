"""
plant node: the reactor model (thesis eq. 3.25) integrated by the compiled reactor_sim.plant.model.rk4_lane.

A composition (docs/architecture.md, the plant node's parts): the samples and the lockstep protocol are
reactor_sim.ros.lockstep's, the real-time fail-safe reactor_sim.ros.failsafe's, the alarm and the single-plant
check reactor_sim.ros.safety's, the input checks reactor_sim.plant.inputs'; the node holds the start
checks, the model with its instruments, and the services.

Publishes `temperature`, `concentrations` and `/clock` (sim time); subscribes `control_input` and
`disturbance`. Lockstep (docs/architecture.md): sample k is published, and the plant takes the RK4 step
k → k+1 only with the control_input and disturbance stamped t_k; /clock ticks every clock_interval samples
(the setpoint and disturbance nodes send their samples that far ahead of a tick). Real time: one step every
h / real_time_factor wall seconds with the latest inputs; a controller silent for longer than
controller_timeout is replaced by failsafe_u until it answers again.

Realism (reactor_sim.plant.instruments, the same stages as the offline loop): a sensor stage publishes on
`temperature` what a sensor reads (noise σ·z_k from the seeded stream (noise_seed, noise_stream), quantisation,
delay in samples) and the truth on `true_temperature`; the valve (positioner deadband, lag τ, rate limit) moves
towards the received u over each step exactly (instruments.actuate_lane, the offline loop's step).
noise_std, quantization, lag, rate_limit and deadband change live
(`ros2 param set`), from the next sample on; with the defaults the plant is the exact model and both topics
carry the same value.

Inputs are checked before they reach the model: NaN/inf holds the last valid value (and is no sign of
life: a controller sending only NaN gets the fail-safe u in real time), u outside [0, 1] is clamped, a
JointState whose name is not [u] (or [d]) is refused; each rejection is counted on `diagnostics` and warned
about (throttled). |T| beyond safety_limit (or non-finite) raises an ERROR alarm and stops the integration;
so does a second publisher on `temperature` or on the plant's /clock (another loop in the same namespace
or on the same clock). Lockstep: a plant that has not stepped yet waits for its inputs (re-publishing sample 0);
once the loop has run, an input missing for controller_timeout stops it only if its publisher is gone (no
matched publisher for controller_timeout): a slow or stopped node is waited for (WARN), as sim time does not
depend on wall time.

Start, stop, reset and re-arm without restarting the process (std_srvs/Trigger services, or the `running`
parameter): `~/start` (running := true; after an alarm: re-armed, integration resumes from the last state
within the limit), `~/stop` (running := false), `~/reset` (back to initial_state at t = 0; the other nodes
follow the jump back of /clock).
"""
from __future__ import annotations

import gc
import math

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState, Temperature
from std_srvs.srv import Trigger

from reactor_control.loop import interface
from reactor_sim.plant import instruments
from reactor_sim.plant.inputs import NON_FINITE, check_input
from reactor_sim.plant.instruments import DelayLine, actuate_lane, reading_lane
from reactor_sim.plant.model import U_MAX, U_MIN, ReactorParameters, load_compiled, singular_start_error
from reactor_sim.plant.realism import NOISE_STREAM, setting_error
from reactor_sim.ros.diagnostics import WARN_THROTTLE_S, Diagnostics
from reactor_sim.ros.failsafe import RealTimeFailSafe
from reactor_sim.ros.lockstep import Lockstep
from reactor_sim.ros.node_runtime import NodeStartError, run_node
from reactor_sim.ros.parameters import ACCEPTED, TableNode, declare, live_changes
from reactor_sim.ros.qos import SAMPLE_QOS
from reactor_sim.ros.safety import Alarm, SinglePlantCheck
from reactor_sim.ros.sim_time import use_sim_time_by_default, wall_timer
from reactor_sim.ros.stamps import set_stamp, stamp_ns

#: header.frame_id of the plant's samples: the reactor vessel they are measured in
FRAME_ID = "reactor"
MODEL_CONSTANTS = tuple(name for name in ReactorParameters.field_names() if name != "arrhenius_unit")
INSTRUMENT_SETTINGS = ("noise_std", "quantization", "lag", "rate_limit", "deadband")


def instrument_setting_error(name: str, value) -> str:
    """Return the realism rule's refusal of a sensor or valve setting ('' for any other setting)."""
    return setting_error(name, value) if name in INSTRUMENT_SETTINGS else ""


class PlantNode(TableNode):
    """
    The plant: its start checks, model and instruments, and its services.

    Its parts are ros.lockstep (the samples and the lockstep protocol), ros.failsafe (real time), ros.safety
    (alarm, single plant) and plant.inputs.
    """

    NODE_NAME = "plant"

    def __init__(self):
        super().__init__(self.NODE_NAME)
        self.exit_code = None
        declare(self, interface.PLANT)

        use_sim_time_by_default(self, clock_in_hand=True)
        value = self._value
        self.h = value("h")
        try:
            self.params = ReactorParameters(**{name: float(value(name)) for name in MODEL_CONSTANTS},
                                            arrhenius_unit=value("arrhenius_unit"))
        except ValueError as error:
            raise NodeStartError(str(error)) from None
        state = [float(v) for v in value("initial_state")]
        if len(state) != 3 or not all(math.isfinite(v) for v in state):
            raise NodeStartError(f"initial_state={state!r}: expected three finite numbers [C_A, C_B, T]")
        if (problem := singular_start_error(state[2], self.params)) is not None:
            raise NodeStartError(f"initial_state={state!r}: {problem}")
        self.initial_state = tuple(state)
        load_compiled()          # compiled (or loaded from the cache) now, not at the first sample
        instruments.load_compiled()
        gc.freeze()              # numba's many long-lived objects: out of every GC pass, and of the exit's
        self.settings = {entry.name: value(entry.name) for entry in interface.PLANT if not entry.read_only}
        for name in INSTRUMENT_SETTINGS:
            if why := setting_error(name, self.settings[name]):
                raise NodeStartError(f"{name}={self.settings[name]!r}: {why}")

        self.diagnostics = Diagnostics(self)
        self.alarm = Alarm(self, self.diagnostics)
        self.failsafe = RealTimeFailSafe(self, self.diagnostics, self.settings)
        self.samples = Lockstep(self, self.diagnostics, self.alarm, self.settings, h=self.h,
                                enabled=value("lockstep"), clock_interval=value("clock_interval"),
                                inputs={"control_input": self.on_control_input, "disturbance": self.on_disturbance},
                                publish_sample=self.publish_sample, step=self.advance)
        self.true_temperatures: list[tuple[int, float]] = []   # (stamp, T) not yet sent
        self.temperature_msg = Temperature()
        self.temperature_msg.header.frame_id = FRAME_ID
        self.true_temperature_msg = Temperature()
        self.true_temperature_msg.header.frame_id = FRAME_ID
        self.concentrations_msg = JointState(name=["C_A", "C_B"], position=[0.0, 0.0])
        self.concentrations_msg.header.frame_id = FRAME_ID
        self.temperature_pub = self.diagnostics.create_publisher(Temperature, "temperature", SAMPLE_QOS)
        self.true_temperature_pub = self.diagnostics.create_publisher(Temperature, "true_temperature", SAMPLE_QOS)
        self.concentrations_pub = self.diagnostics.create_publisher(JointState, "concentrations", SAMPLE_QOS)
        self.restart_state()
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self.step_timer = None
        self.watchdog = wall_timer(self, min(0.05, self.settings["retry_interval"]), self.on_watchdog)
        self.single_plant = SinglePlantCheck(self, self.alarm, self.temperature_pub, self.samples.clock_pub)
        self.create_service(Trigger, "~/start", self.on_start)
        self.create_service(Trigger, "~/stop", self.on_stop)
        self.create_service(Trigger, "~/reset", self.on_reset)
        if self.settings["running"]:
            self.start()

    @property
    def lockstep(self) -> bool:
        return self.samples.enabled

    @property
    def disturbances(self) -> dict[int, float]:
        """Return the lockstep disturbances held by stamp."""
        return self.samples.disturbances

    def restart_state(self) -> None:
        """
        Go back to the state at t = 0.

        initial_state, the sensor's noise stream and delay line and the valve as at start, no input yet, no
        alarm, nothing published.
        """
        value = self._value
        self.x = self.initial_state
        self.noise = np.random.default_rng([value("noise_seed"), NOISE_STREAM, value("noise_stream")])
        first_reading = self.sensor_reading()
        self.measured = DelayLine(value("delay"), first_reading)
        self.measured_temperature = self.measured.push(first_reading)
        self.valve = float(value("initial_valve"))
        self.target = self.valve
        self.samples.restart()
        self.alarm.raised = False
        self.failsafe.reset()
        self.finished = False

    def _set_running(self, running: bool, response):
        result = self.set_parameters([Parameter("running", value=running)])[0]
        response.success, response.message = result.successful, result.reason or (
            f"running: integration from t = {self.samples.k * self.h:g} s" if running else
            f"stopped at t = {self.samples.k * self.h:g} s")
        return response

    def rearm(self) -> None:
        """After an alarm: clear it; integration resumes from the last state within the limit."""
        self.alarm.rearm(f"re-armed: integration resumes at t = {self.samples.k * self.h:g} s")

    def on_start(self, request, response):
        if self.finished:
            response.success, response.message = False, (
                f"end_time {self.settings['end_time']:g} s reached: nothing to start (raise end_time to go on, or "
                f"~/reset to run again)")
            return response
        if self.settings["running"] and self.alarm.raised:
            self.rearm()
            self.start()
        return self._set_running(True, response)

    def on_stop(self, request, response):
        return self._set_running(False, response)

    def on_reset(self, request, response):
        """Back to initial_state at t = 0, running or not as before (sample 0 is published when running)."""
        self.publish_true_temperatures()
        self.restart_state()
        self.diagnostics.report(Diagnostics.OK, "reset to initial_state at t = 0")
        self.get_logger().info("reset to initial_state at t = 0")
        if self.settings["running"]:
            self.start()
        response.success, response.message = True, "reset to initial_state at t = 0"
        return response

    def _value(self, name):
        return self.get_parameter(name).value

    def on_set_parameters(self, parameters) -> SetParametersResult:
        """
        Apply a change of a live setting from the next sample on.

        Its table entry checked it, and the realism rule checks a sensor or valve setting.
        """
        changes, refusal = live_changes(parameters, self.settings, instrument_setting_error)
        if refusal:
            return refusal
        was_running = self.settings["running"]
        self.settings.update(changes)
        if "real_time_factor" in changes and self.step_timer is not None:
            self.step_timer.cancel()
            self.step_timer = wall_timer(self, self.h / self.settings["real_time_factor"], self.on_tick)
        if self.settings["running"] and not was_running:
            self.rearm()
            self.start()
        elif "end_time" in changes and self.finished and self.samples.k < self.samples.last_k:
            self.resume_after_the_end()
        return ACCEPTED

    def resume_after_the_end(self) -> None:
        """end_time raised after it was reached: the integration goes on from the last sample (its answer held)."""
        self.finished = self.samples.final_answered = False
        message = (f"end_time raised to {self.settings['end_time']:g} s: integration resumes at "
                   f"t = {self.samples.k * self.h:g} s")
        self.get_logger().info(message)
        self.diagnostics.report(Diagnostics.OK, message)
        if self.settings["running"] and not self.alarm.raised:
            self.start()

    def start(self) -> None:
        """
        Begin (or resume) integrating.

        Lockstep: publish sample 0, or step if the current sample was answered while paused (the watchdog
        re-publishes it otherwise); real time: start the step timer.
        """
        self.failsafe.start()
        if self.lockstep:
            self.samples.start()
        elif self.step_timer is None:
            self.publish_sample()
            self.step_timer = wall_timer(self, self.h / self.settings["real_time_factor"], self.on_tick)

    def publish_sample(self) -> None:
        """
        Protocol step 1: sample k published.

        temperature stamped t_k (what the controller waits for), /clock = t_k when the sample carries a tick,
        with the true temperatures up to it, concentrations.
        """
        stamp, tick = self.samples.begin_sample()
        header = self.temperature_msg.header
        set_stamp(header.stamp, stamp)
        self.temperature_msg.temperature = self.measured_temperature
        self.temperature_pub.publish(self.temperature_msg)
        self.true_temperatures.append((stamp, float(self.x[2])))
        if tick:
            self.publish_true_temperatures()
        self.samples.publish_clock(stamp, tick)
        if self.concentrations_pub.get_subscription_count():   # built only for a reader (cascade, nmpc, a bag)
            self.concentrations_msg.header.stamp = header.stamp
            self.concentrations_msg.position[0] = self.x[0]
            self.concentrations_msg.position[1] = self.x[1]
            self.concentrations_pub.publish(self.concentrations_msg)

    def publish_true_temperatures(self) -> None:
        """
        Send the true temperatures held since the last /clock tick, each stamped with its sample.

        true_temperature is an observer's topic (the runner's monitor, a bag): sent with the tick (in real
        time: every sample), its reader wakes once per tick rather than once per sample of the CPU-bound
        lockstep loop; the watchdog sends what a paused or stopped loop holds.
        """
        msg = self.true_temperature_msg
        for stamp, temperature in self.true_temperatures:
            set_stamp(msg.header.stamp, stamp)
            msg.temperature = temperature
            self.true_temperature_pub.publish(msg)
        self.true_temperatures.clear()

    def count(self, verdict, topic: str) -> None:
        """
        Count a refused or clamped input on diagnostics.

        Its warning is logged where it is decided: rclpy throttles a log call per call site, so each kind of input
        fault keeps a throttle of its own (one shared site let a disturbance warning silence the control_input ones).
        """
        self.diagnostics.count(verdict.counter(topic))

    def on_control_input(self, msg: JointState) -> None:
        """
        Check a control_input (plant.inputs), then take it.

        A misnamed one is ignored, a non-finite one holds u (and is no sign of life in real time), one outside
        [U_MIN, U_MAX] is clamped.
        """
        verdict = check_input("control_input", "u", msg.name, msg.position, (U_MIN, U_MAX))
        u = verdict.value
        if verdict.kind == NON_FINITE:
            self.count(verdict, "control_input")
            self.get_logger().warn(f"{verdict.problem}: holding u = {self.samples.u}",
                                   throttle_duration_sec=WARN_THROTTLE_S)
            if not self.lockstep:          # no sign of life: the fail-safe timer keeps running
                return
            u = self.settings["failsafe_u"] if self.samples.u is None else self.samples.u
        elif verdict.kind:
            self.count(verdict, "control_input")
            self.get_logger().warn(verdict.problem, throttle_duration_sec=WARN_THROTTLE_S)
            if u is None:
                return
        self.failsafe.heard()
        self.samples.take_u(u, stamp_ns(msg.header.stamp))

    def on_disturbance(self, msg: JointState) -> None:
        """Check a disturbance (plant.inputs), then take it: a misnamed one is ignored, a non-finite one holds d."""
        verdict = check_input("disturbance", "d", msg.name, msg.position)
        d = verdict.value
        if verdict.kind == NON_FINITE:
            self.count(verdict, "disturbance")
            self.get_logger().warn(f"{verdict.problem}: holding d = {self.samples.d}",
                                   throttle_duration_sec=WARN_THROTTLE_S)
            d = self.samples.d
        elif verdict.kind:
            self.count(verdict, "disturbance")
            self.get_logger().warn(verdict.problem, throttle_duration_sec=WARN_THROTTLE_S)
            return
        self.samples.take_d(d, stamp_ns(msg.header.stamp))

    def sensor_reading(self) -> float:
        """Read the current true temperature as the sensor does (draws the sample's noise: once per sample)."""
        z = float(self.noise.standard_normal(1)[0])
        return reading_lane(float(self.x[2]), z, self.settings["noise_std"], self.settings["quantization"])

    def advance(self, u: float, d: float) -> None:
        """
        Step to the next sample: the positioner, the plant's step, the safety check and the sensor stage.

        The positioner's target for u, the plant's step with the exact valve path and d held (thesis appendix B's RK4),
        the safety check, the sensor stage, then the next sample (instruments.actuate_lane, the offline loop's step).
        """
        settings = self.settings
        c_a, c_b, temperature, valve, target = actuate_lane(self.params.row, self.x[0], self.x[1], self.x[2],
                                                            self.valve, self.target, float(u), float(d),
                                                            settings["deadband"], settings["lag"],
                                                            settings["rate_limit"], self.h)
        if not abs(temperature) <= settings["safety_limit"]:
            self.alarm.trip(f"temperature {temperature} °C at t = {(self.samples.k + 1) * self.h:g} s beyond "
                            f"safety_limit {settings['safety_limit']} °C: integration stopped")
            return                 # nothing applied: a re-armed plant takes this step again
        self.valve, self.target = valve, target
        self.x = (c_a, c_b, temperature)
        first = self.samples.next_sample()
        self.measured_temperature = self.measured.push(self.sensor_reading())
        if self.diagnostics.level == Diagnostics.WARN and (self.lockstep or first):
            self.diagnostics.report(Diagnostics.OK, "the loop runs" if first else
                                    f"the loop runs again at t = {self.samples.k * self.h:g} s")
        self.publish_sample()
        if self.samples.k >= self.samples.last_k:
            self.report_finished()

    def report_finished(self) -> None:
        """Say once that the last sample (end_time) is out (the plant stays up; `~/reset` runs it again)."""
        if not self.finished:
            self.finished = True
            message = f"end_time {self.settings['end_time']:g} s reached: integration finished"
            self.get_logger().info(message)
            self.diagnostics.report(Diagnostics.OK, message)

    def on_tick(self) -> None:
        """Real time: step with the latest inputs (fail-safe u if the controller is silent), publish."""
        samples = self.samples
        if not self.settings["running"] or self.alarm.raised or samples.k >= samples.last_k:
            if samples.k >= samples.last_k:
                self.report_finished()
            return
        self.advance(self.failsafe.u(samples.u), samples.d)

    def on_watchdog(self) -> None:
        """Send what a paused or stopped loop holds of true_temperature, then run the lockstep watchdog."""
        self.publish_true_temperatures()
        self.samples.watch()


def main(args=None) -> int:
    return run_node(PlantNode, args)
