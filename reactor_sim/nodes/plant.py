"""
plant node: the reactor model (thesis eq. 3.25) integrated by the compiled reactor_sim.plant.model.rk4_lane.

Publishes `temperature`, `concentrations` and `/clock` (sim time); subscribes `control_input` and
`disturbance`. Lockstep (docs/architecture.md): sample k is published, and the plant takes the RK4 step
k → k+1 only with the control_input and disturbance stamped t_k; /clock ticks every clock_interval samples
(the setpoint and disturbance nodes send their samples that far ahead of a tick). Real time: one step every
h / real_time_factor wall seconds with the latest inputs; a controller silent for longer than
controller_timeout is replaced by failsafe_u until it answers again.

Realism (reactor_sim.plant.instruments, the same stages as the offline loop): a sensor stage publishes on
`temperature` what a sensor reads (noise σ·z_k from the seeded stream (noise_seed, noise_stream), quantisation,
delay in samples) and the truth on `true_temperature`; the valve (positioner deadband, lag τ, rate limit) moves
towards the received u over each step exactly (instruments.plant_step_lane, the offline loop's step).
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
import time

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState, Temperature
from std_srvs.srv import Trigger

from reactor_sim.plant import instruments

from reactor_control.loop import interface
from reactor_sim.plant.instruments import DelayLine, actuate_lane, reading_lane
from reactor_sim.plant.model import U_MAX, U_MIN, ReactorParameters, load_compiled, singular_start_error
from reactor_sim.plant.realism import NOISE_STREAM, setting_error
from reactor_sim.ros.diagnostics import WARN_THROTTLE_S, Diagnostics
from reactor_sim.ros.node_runtime import NodeStartError, run_node
from reactor_sim.ros.parameters import ACCEPTED, RCLPY_PARAMETERS, TableNode, declare, rejected
from reactor_sim.ros.qos import CLOCK_QOS, SAMPLE_QOS
from reactor_sim.ros.sim_time import feed_sim_time, use_sim_time_by_default, wall_timer
from reactor_sim.ros.stamps import in_lookahead_window, sample_stamp_ns, set_stamp, stamp_ns

EXIT_CONTROLLER_SILENT = 3
SINGLE_PLANT_CHECK_S = 0.5
#: header.frame_id of the plant's samples: the reactor vessel they are measured in
FRAME_ID = "reactor"
MODEL_CONSTANTS = tuple(name for name in ReactorParameters.field_names() if name != "arrhenius_unit")
INSTRUMENT_SETTINGS = ("noise_std", "quantization", "lag", "rate_limit", "deadband")


class PlantNode(TableNode):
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
        self.lockstep = value("lockstep")
        self.clock_interval = value("clock_interval")
        self.settings = {entry.name: value(entry.name) for entry in interface.PLANT if not entry.read_only}
        for name in INSTRUMENT_SETTINGS:
            if why := setting_error(name, self.settings[name]):
                raise NodeStartError(f"{name}={self.settings[name]!r}: {why}")
        self.restart_state()

        self.clock_msg = Clock()
        self.true_temperatures: list[tuple[int, float]] = []   # (stamp, T) not yet sent
        self.temperature_msg = Temperature()
        self.temperature_msg.header.frame_id = FRAME_ID
        self.true_temperature_msg = Temperature()
        self.true_temperature_msg.header.frame_id = FRAME_ID
        self.concentrations_msg = JointState(name=["C_A", "C_B"], position=[0.0, 0.0])
        self.concentrations_msg.header.frame_id = FRAME_ID
        self.diagnostics = Diagnostics(self)
        self.clock_pub = self.diagnostics.create_publisher(Clock, "/clock", CLOCK_QOS)
        self.temperature_pub = self.diagnostics.create_publisher(Temperature, "temperature", SAMPLE_QOS)
        self.true_temperature_pub = self.diagnostics.create_publisher(Temperature, "true_temperature", SAMPLE_QOS)
        self.concentrations_pub = self.diagnostics.create_publisher(JointState, "concentrations", SAMPLE_QOS)
        #: the lockstep inputs by name, and since when (wall) each has had no matched publisher
        self.inputs = {"control_input": self.create_subscription(JointState, "control_input", self.on_control_input,
                                                                 SAMPLE_QOS),
                       "disturbance": self.create_subscription(JointState, "disturbance", self.on_disturbance,
                                                               SAMPLE_QOS)}
        self.unmatched_since: dict[str, float] = {}
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self.step_timer = None
        self.watchdog = wall_timer(self, min(0.05, self.settings["retry_interval"]), self.on_watchdog)
        self.clock_clash_seen = False
        wall_timer(self, SINGLE_PLANT_CHECK_S, self.check_single_plant)
        self.create_service(Trigger, "~/start", self.on_start)
        self.create_service(Trigger, "~/stop", self.on_stop)
        self.create_service(Trigger, "~/reset", self.on_reset)
        if self.settings["running"]:
            self.start()

    def restart_state(self) -> None:
        """
        Reset to the state at t = 0.

        initial_state, the sensor's noise stream and delay line and the valve as at start, no input yet, no alarm,
        nothing published.
        """
        value = self._value
        self.x = self.initial_state
        self.noise = np.random.default_rng([value("noise_seed"), NOISE_STREAM, value("noise_stream")])
        first_reading = self.sensor_reading()
        self.measured = DelayLine(value("delay"), first_reading)
        self.measured_temperature = self.measured.push(first_reading)
        self.valve = float(value("initial_valve"))
        self.target = self.valve
        self.k = 0
        self.stamp = 0
        self.u = None
        self.u_stamp = -1
        self.d = 0.0
        self.disturbances: dict[int, float] = {}
        self.stopped = False
        self.failsafe = False
        self.stepped = False
        self.finished = False
        self.final_answered = False
        self.published_at = 0.0
        self.sample_since = 0.0
        self.last_u_wall = time.monotonic()

    def _set_running(self, running: bool, response):
        result = self.set_parameters([Parameter("running", value=running)])[0]
        response.success, response.message = result.successful, result.reason or (
            f"running: integration from t = {self.k * self.h:g} s" if running else
            f"stopped at t = {self.k * self.h:g} s")
        return response

    def rearm(self) -> None:
        """After an alarm: clear it; integration resumes from the last state within the limit."""
        if self.stopped:
            self.stopped = False
            message = f"re-armed: integration resumes at t = {self.k * self.h:g} s"
            self.get_logger().info(message)
            self.diagnostics.report(Diagnostics.OK, message)

    def on_start(self, request, response):
        if self.finished:
            response.success, response.message = False, (
                f"end_time {self.settings['end_time']:g} s reached: nothing to start (raise end_time to go on, or "
                f"~/reset to run again)")
            return response
        if self.settings["running"] and self.stopped:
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
        Check a change of a live setting by its table entry and apply it from the next sample on.

        A sensor/actuator setting is also checked by the realism rule.
        """
        changes = {}
        for parameter in parameters:
            if parameter.name in RCLPY_PARAMETERS:
                continue
            if parameter.name not in self.settings:
                return rejected(parameter.name, parameter.value, "cannot be changed while the node runs")
            why = setting_error(parameter.name, parameter.value) if parameter.name in INSTRUMENT_SETTINGS else ""
            if why:
                return rejected(parameter.name, parameter.value, why)
            changes[parameter.name] = parameter.value
        was_running = self.settings["running"]
        self.settings.update(changes)
        if "real_time_factor" in changes and self.step_timer is not None:
            self.step_timer.cancel()
            self.step_timer = wall_timer(self, self.h / self.settings["real_time_factor"], self.on_tick)
        if self.settings["running"] and not was_running:
            self.rearm()
            self.start()
        elif "end_time" in changes and self.finished and self.k < self.last_k:
            self.resume_after_the_end()
        return ACCEPTED

    def resume_after_the_end(self) -> None:
        """end_time raised after it was reached: the integration goes on from the last sample (its answer held)."""
        self.finished = self.final_answered = False
        message = (f"end_time raised to {self.settings['end_time']:g} s: integration resumes at "
                   f"t = {self.k * self.h:g} s")
        self.get_logger().info(message)
        self.diagnostics.report(Diagnostics.OK, message)
        if self.settings["running"] and not self.stopped:
            self.start()

    @property
    def last_k(self) -> int:
        end = self.settings["end_time"]
        return math.inf if math.isinf(end) else int(round(end / self.h))

    def start(self) -> None:
        """
        Begin (or resume) integrating.

        Lockstep: publish sample 0, or step if the current sample was answered while paused (the watchdog re-publishes
        it otherwise); real time: start the step timer.
        """
        self.last_u_wall = self.sample_since = time.monotonic()
        if self.lockstep:
            if self.published_at:
                self.try_step()
            else:
                self.publish_sample()
        elif self.step_timer is None:
            self.publish_sample()
            self.step_timer = wall_timer(self, self.h / self.settings["real_time_factor"], self.on_tick)

    def publish_sample(self) -> None:
        """
        Publish temperature stamped t_k (what the controller waits for), /clock = t_k and concentrations.

        /clock = t_k in lockstep is sent every clock_interval-th sample, a re-published one and the last, with the true
        temperatures up to it; concentrations as in protocol step 1.
        """
        stamp = sample_stamp_ns(self.k, self.h)
        republished = stamp == self.stamp
        if not republished:
            self.sample_since = time.monotonic()
        self.stamp = stamp
        header = self.temperature_msg.header
        set_stamp(header.stamp, stamp)
        self.temperature_msg.temperature = self.measured_temperature
        self.temperature_pub.publish(self.temperature_msg)
        self.true_temperatures.append((stamp, float(self.x[2])))
        set_stamp(self.clock_msg.clock, stamp)
        if not self.lockstep or republished or self.k % self.clock_interval == 0 or self.k >= self.last_k:
            self.publish_true_temperatures()
            self.clock_pub.publish(self.clock_msg)
        feed_sim_time(self, self.clock_msg)
        if self.concentrations_pub.get_subscription_count():   # built only for a reader (cascade, nmpc, a bag)
            self.concentrations_msg.header.stamp = header.stamp
            self.concentrations_msg.position[0] = self.x[0]
            self.concentrations_msg.position[1] = self.x[1]
            self.concentrations_pub.publish(self.concentrations_msg)
        self.published_at = time.monotonic()

    def publish_true_temperatures(self) -> None:
        """
        Publish the true temperatures held since the last /clock tick, each stamped with its sample.

        true_temperature is an observer's topic (the runner's monitor, a bag): sent with the tick (in real time: every
        sample), its reader wakes once per tick rather than once per sample of the CPU-bound lockstep loop; the watchdog
        sends what a paused or stopped loop holds.
        """
        msg = self.true_temperature_msg
        for stamp, temperature in self.true_temperatures:
            set_stamp(msg.header.stamp, stamp)
            msg.temperature = temperature
            self.true_temperature_pub.publish(msg)
        self.true_temperatures.clear()

    def misnamed(self, msg: JointState, name: str, topic: str) -> bool:
        """Refuse and count a JointState named other than [name] (an unnamed one is taken as it is)."""
        if not msg.name or list(msg.name) == [name]:
            return False
        self.diagnostics.count(f"rejected_{topic}_misnamed")
        self.get_logger().warn(f"{topic} named {list(msg.name)}, expected [{name!r}]: ignored",
                               throttle_duration_sec=WARN_THROTTLE_S)
        return True

    def on_control_input(self, msg: JointState) -> None:
        if self.misnamed(msg, "u", "control_input"):
            return
        u = msg.position[0] if len(msg.position) == 1 else math.nan
        if not math.isfinite(u):
            self.diagnostics.count("rejected_control_input_nonfinite")
            self.get_logger().warn(f"control_input {list(msg.position)} is not one finite value: holding u = "
                                   f"{self.u}", throttle_duration_sec=WARN_THROTTLE_S)
            if not self.lockstep:          # no sign of life: the fail-safe timer keeps running
                return
            u = self.settings["failsafe_u"] if self.u is None else self.u
        elif not U_MIN <= u <= U_MAX:
            self.diagnostics.count("clamped_control_input")
            self.get_logger().warn(f"control_input u = {u} outside [{U_MIN}, {U_MAX}]: clamped",
                                   throttle_duration_sec=WARN_THROTTLE_S)
            u = min(max(u, U_MIN), U_MAX)
        self.u = u
        self.u_stamp = stamp_ns(msg.header.stamp)
        self.last_u_wall = time.monotonic()
        if self.k >= self.last_k and self.u_stamp == self.stamp:
            self.final_answered = True     # the loop is done: nothing to time out on from here
        if self.failsafe:
            self.failsafe = False
            self.get_logger().info("control_input is back: fail-safe ended")
            self.diagnostics.report(Diagnostics.OK, "control_input is back")
        if self.lockstep:
            self.try_step()

    def on_disturbance(self, msg: JointState) -> None:
        if self.misnamed(msg, "d", "disturbance"):
            return
        d = msg.position[0] if len(msg.position) == 1 else math.nan
        if not math.isfinite(d):
            self.diagnostics.count("rejected_disturbance_nonfinite")
            self.get_logger().warn(f"disturbance {list(msg.position)} is not one finite value: holding d = "
                                   f"{self.d}", throttle_duration_sec=WARN_THROTTLE_S)
            d = self.d
        self.d = d
        if self.lockstep:
            stamp = stamp_ns(msg.header.stamp)
            if in_lookahead_window(stamp, self.stamp, self.h):
                self.disturbances[stamp] = d
            elif stamp > self.stamp:
                self.diagnostics.count("ignored_disturbance_stamp")
            if stamp == self.stamp:
                self.try_step()

    def try_step(self) -> None:
        """Lockstep protocol step 4: integrate once both inputs of the current sample are here."""
        if (self.u_stamp == self.stamp and self.stamp in self.disturbances and self.settings["running"]
                and not self.stopped and self.k < self.last_k):
            self.u_stamp = -1
            d = self.disturbances.pop(self.stamp)
            if len(self.disturbances) > 8:
                for stamp in [s for s in self.disturbances if s < self.stamp]:
                    del self.disturbances[stamp]
            self.advance(self.u, d)

    def sensor_reading(self) -> float:
        """Return the sensor's reading of the current true temperature (draws the sample's noise: once per sample)."""
        z = float(self.noise.standard_normal(1)[0])
        return reading_lane(float(self.x[2]), z, self.settings["noise_std"], self.settings["quantization"])

    def advance(self, u: float, d: float) -> None:
        """
        Step to the next sample: the positioner, the plant's step, the safety check and the sensor stage.

        The positioner's target for u, the plant's step with the exact valve path and d held (thesis appendix B's RK4),
        the safety check, the sensor stage, then the next sample.
        """
        settings = self.settings
        c_a, c_b, temperature, valve, target = actuate_lane(self.params.row, self.x[0], self.x[1], self.x[2],
                                                            self.valve, self.target, float(u), float(d),
                                                            settings["deadband"], settings["lag"],
                                                            settings["rate_limit"], self.h)
        x = (c_a, c_b, temperature)
        if not abs(temperature) <= self.settings["safety_limit"]:
            self.stopped = True
            reason = (f"temperature {temperature} °C at t = {(self.k + 1) * self.h:g} s beyond safety_limit "
                      f"{self.settings['safety_limit']} °C: integration stopped")
            self.get_logger().error(reason)
            self.diagnostics.report(Diagnostics.ERROR, reason)
            return                 # nothing applied: a re-armed plant takes this step again
        self.valve, self.target = valve, target
        self.x = x
        self.k += 1
        self.measured_temperature = self.measured.push(self.sensor_reading())
        if self.diagnostics.level == Diagnostics.WARN and (self.lockstep or not self.stepped):
            self.diagnostics.report(Diagnostics.OK, "the loop runs" if not self.stepped else
                                    f"the loop runs again at t = {self.k * self.h:g} s")
        self.stepped = True
        self.publish_sample()
        if self.k >= self.last_k:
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
        if not self.settings["running"] or self.stopped or self.k >= self.last_k:
            if self.k >= self.last_k:
                self.report_finished()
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
        self.advance(u, self.d)

    def check_single_plant(self) -> None:
        """
        Two plants in one namespace (a second one started by mistake) would both answer the controller.

        The first that sees another publisher on its temperature topic stops integrating and raises an ERROR. Another
        publisher on the clock alone is another loop, once it is seen on two checks in a row (a second plant's clock may
        be discovered a moment before its temperature).
        """
        clock_clash = self.count_publishers(self.clock_pub.topic_name) > 1
        confirmed_clock_clash, self.clock_clash_seen = clock_clash and self.clock_clash_seen, clock_clash
        for publisher, other, clash in (
                (self.temperature_pub, "another plant runs in this namespace", True),
                (self.clock_pub, "another loop publishes sim time on this clock (start namespaced loops with "
                                 "-r __ns:=/NS: their clock is /NS/clock)", confirmed_clock_clash)):
            topic = publisher.topic_name
            publishers = self.count_publishers(topic)
            if publishers > 1 and clash and not self.stopped:
                self.stopped = True
                reason = f"{publishers} publishers on {topic}: {other}; integration stopped"
                self.get_logger().error(reason)
                self.diagnostics.report(Diagnostics.ERROR, reason)

    def on_watchdog(self) -> None:
        """
        Lockstep: re-publish an unanswered sample; stop with an error only when an input's node is gone.

        A sample unanswered for controller_timeout is a stall; it ends the experiment only when the missing
        input has had no matched publisher for controller_timeout (its node exited, or left the graph when its
        DDS lease ran out). A publisher still matched is a slow node (a loaded machine, a stopped process): the
        plant reports WARN and waits, since sim time does not depend on wall time.
        """
        self.publish_true_temperatures()
        if not self.lockstep or not self.settings["running"] or self.stopped or self.exit_code is not None:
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
            self.get_logger().error(reason)
            self.diagnostics.report(Diagnostics.ERROR, reason)
            self.exit_code = EXIT_CONTROLLER_SILENT
            return
        if waited > timeout and self.diagnostics.level == Diagnostics.OK:
            matched = (f" for {waited:.3g} s: its publisher is matched (a slow node, not a gone one)" if self.stepped
                       else "")
            self.diagnostics.report(Diagnostics.WARN, f"waiting for {' and '.join(missing)} of sample t = "
                                                      f"{self.k * self.h:g} s" + matched)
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


def main(args=None) -> int:
    return run_node(PlantNode, args)
