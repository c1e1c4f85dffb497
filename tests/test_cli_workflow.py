"""
Issue 14, the standalone `ros2 run` workflow with real node processes over Fast DDS.

Driven as the ros2 CLI would (tests/ros_cli.py: SetParameters, Trigger service calls, default-QoS publishers):

- a profile and a controller switched field by field (fields first, the switch last) publish no value the
  parameters did not ask for: the whole run equals an offline run that makes the same changes at the same sample;
- re-arm after a safety alarm (raise the limit, `~/start`) and `~/reset` of the experiment, processes kept;
- two loops started by hand in /r1 and /r2 keep their sim times apart (each equals the offline run), and two
  plants on one clock are refused loudly;
- real time: NaN and misnamed control_input keep the plant's fail-safe; a default `ros2 topic pub` to
  disturbance is taken.
"""
from __future__ import annotations

import math
import os
import time

import numpy as np
import pytest

from reactor_control.laws.controllers import Controller, Gains
from reactor_control.loop.experiment import load_experiment
from reactor_control.loop.interface import LOOKAHEAD
from reactor_sim.plant.model import ReactorParameters, rk4_step
from reactor_sim.plant.profiles import Exponential, Step
from reactor_control.loop.simulate import run_experiment
from tests.ros_cli import Cli
from tests.rosgraph import NodeProcess, ros_context, ros_env, wait_until
from conftest import CONFIG

pytestmark = pytest.mark.ros

DOMAIN_ID = 164
NODES = ("plant", "controller", "setpoint", "disturbance")
EXPERIMENT = load_experiment(CONFIG / "pid_setpoint.yaml")
H = EXPERIMENT.h


class Watch:
    """
    Samples of one namespace by index k, and its diagnostics statuses, through the Cli's node.

    The samples are temperature, control_input, setpoint and controller_state.
    """

    def __init__(self, cli: Cli, namespace: str):
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import JointState, Temperature

        from reactor_control.loop.ros_names import status_node
        from reactor_sim.ros.qos import DIAGNOSTICS_QOS, SAMPLE_QOS
        from reactor_sim.ros.stamps import stamp_ns

        self.cli = cli
        self.y, self.u, self.ys, self.state, self.statuses = {}, {}, {}, {}, []

        def keep(store, read):
            def callback(msg):
                store[round(stamp_ns(msg.header.stamp) / (H * 1e9))] = read(msg)
            return callback

        node = cli.node
        node.create_subscription(Temperature, f"/{namespace}/temperature", keep(self.y, lambda m: m.temperature),
                                 SAMPLE_QOS)
        node.create_subscription(Temperature, f"/{namespace}/setpoint", keep(self.ys, lambda m: m.temperature),
                                 SAMPLE_QOS)
        node.create_subscription(JointState, f"/{namespace}/control_input", keep(self.u, lambda m: m.position[0]),
                                 SAMPLE_QOS)
        node.create_subscription(JointState, f"/{namespace}/controller_state",
                                 keep(self.state, lambda m: dict(zip(m.name, m.position))), SAMPLE_QOS)
        node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: self.statuses.extend(
            s for s in m.status if status_node(s.name, namespace)), DIAGNOSTICS_QOS)

    def last(self) -> int:
        return max(self.u, default=-1)

    def counts(self) -> tuple:
        return len(self.y), len(self.u), len(self.ys), len(self.state)

    def quiet(self, seconds: float = 0.5) -> None:
        """Spin until nothing new came for ``seconds``."""
        previous = None
        while self.counts() != previous:
            previous = self.counts()
            deadline = time.monotonic() + seconds
            while time.monotonic() < deadline:
                self.cli.spin(0.05)

    def every_sample(self, last: int) -> None:
        """
        Spin until y, u and ys hold every sample 0..last.

        A sample that a reliable reader got late (its shared-memory delivery dropped while the machine was busy) is
        repaired at the writer's next heartbeat, seconds later: quiet() alone can end before it.
        """
        def whole() -> bool:
            return all(k in self.y and k in self.u and k in self.ys for k in range(last + 1))
        assert wait_until(whole, 30, spin=self.cli.spin), [k for k in range(last + 1) if k not in self.y]


def watched(cli: Cli, namespace: str) -> None:
    """Wait until the watch sees every publisher of the loop."""
    assert wait_until(lambda: all(cli.node.count_publishers(f"/{namespace}/{topic}") == 1 for topic in (
        "temperature", "control_input", "setpoint", "controller_state")), 60, spin=cli.spin)
    deadline = time.monotonic() + 0.5
    while time.monotonic() < deadline:
        cli.spin(0.05)


def start_when_watched(cli: Cli, namespace: str) -> None:
    """`ros2 service call /NS/plant/start std_srvs/srv/Trigger` once the watch sees every publisher."""
    from std_srvs.srv import Trigger

    watched(cli, namespace)
    answer = cli.service_call(f"/{namespace}/plant/start", Trigger)
    assert answer.success, answer.message


@pytest.fixture
def started():
    """Return the node processes a test starts (start_loop, start), stopped however the test ends."""
    processes = []
    yield processes
    for process in processes:
        process.kill_group()


def start(started: list, command: list, env: dict) -> NodeProcess:
    started.append(NodeProcess.start(command, env))
    return started[-1]


def start_loop(started: list, namespace: str, env: dict, **plant) -> dict:
    extra = [a for name, value in plant.items() for a in ("-p", f"{name}:={value}")]
    return {name: start(started, [name, "--ros-args", "-r", f"__ns:=/{namespace}",
                                  *(extra if name == "plant" else [])], env) for name in NODES}


def stop_loop(processes: dict) -> dict:
    outputs = {name: p.output() for name, p in processes.items()}
    for process in processes.values():
        process.kill_group()
    return outputs


def run_until(cli: Cli, watch: Watch, plant: str, k: int) -> int:
    """Resume the paused plant until sample k is answered, pause it, wait until quiet: the last answered k."""
    assert cli.param_set(plant, running=True)[0].successful
    assert wait_until(lambda: watch.last() >= k, 120, spin=cli.spin), f"stuck at {watch.last()}"
    assert cli.param_set(plant, running=False)[0].successful
    watch.quiet()
    return watch.last()


def offline_loop(steps: int, changes: dict, setpoint_of) -> tuple[np.ndarray, np.ndarray]:
    """
    Run the PID setpoint loop of config/pid_setpoint.yaml offline, with changes before given samples.

    Controller.configure(**changes[k]) runs before sample k is computed; setpoint_of(k) gives ys_k.
    """
    params = ReactorParameters()
    law = Controller("pid", EXPERIMENT.gains, H)
    x = np.array([0.0, 0.0, 25.0])
    y, u = [], []
    for k in range(steps + 1):
        if k in changes:
            law.configure(**changes[k])
        if k == 0:
            law.reset(setpoint_of(0), x[2], integral=0.0)
        u.append(float(law.update(setpoint_of(k), x[2]).u))
        y.append(float(x[2]))
        x = rk4_step(x, u[-1], 0.0, H, params)
    return np.array(y), np.array(u)


def test_profile_and_controller_switched_field_by_field_publish_no_foreign_value(started):
    namespace = f"switch_{os.getpid()}"
    env = ros_env(DOMAIN_ID)
    processes = start_loop(started, namespace, env, running="false", end_time="1000.0")
    plant, controller, setpoint = (f"/{namespace}/{n}" for n in ("plant", "controller", "setpoint"))
    exponential = {"offset": 40.0, "amplitude": 10.0, "rate": 0.1}
    tdof = {"kp": 1.0971, "ki": 0.1237, "kd": 0.6151}
    with ros_context(DOMAIN_ID) as context:
        cli = Cli(context)
        try:
            watch = Watch(cli, namespace)
            watched(cli, namespace)
            k0 = run_until(cli, watch, plant, 200)
            for name, value in exponential.items():     # fields of a profile not in use: nothing changes
                assert cli.param_set(setpoint, **{name: value})[0].successful, name
            for name, value in (("sigma", 2.0), ("alpha", 0.0046), ("beta", 0.0463)):   # unused by pid
                assert cli.param_set(controller, **{name: value})[0].successful, name
            k1 = run_until(cli, watch, plant, k0 + 100)
            assert cli.param_set(setpoint, profile="exponential")[0].successful   # the switch, last
            k2 = run_until(cli, watch, plant, k1 + 100)
            assert cli.param_set_atomically(controller, controller_type="tdof_npid", **tdof).successful
            k3 = run_until(cli, watch, plant, k2 + 200)
            watch.every_sample(k3)
        finally:
            cli.close()
    outputs = stop_loop(processes)
    step, exp = Step(initial=25.0, final=50.0, time=0.0), Exponential(**exponential)
    switched = min(k for k in range(k1 + 1, k3 + 1) if watch.ys[k] != 50.0)
    assert k1 + 1 <= switched <= k1 + LOOKAHEAD + 1    # from the first sample not yet sent (the tick's window)
    assert all(watch.ys[k] == step(k * H) for k in range(switched)), "a setpoint sample before the switch changed"
    assert all(watch.ys[k] == exp(k * H) for k in range(switched, k3 + 1)), "a foreign setpoint value"
    y, u = offline_loop(k3, {k2 + 1: {"controller_type": "tdof_npid",
                                      "gains": Gains(**tdof, alpha=0.0046, beta=0.0463, n=10.0, sigma=2.0)}},
                        lambda k: step(k * H) if k < switched else exp(k * H))
    got_y = np.array([watch.y[k] for k in range(k3 + 1)])
    got_u = np.array([watch.u[k] for k in range(k3 + 1)])
    assert np.max(np.abs(got_y - y)) <= 1e-9, outputs
    assert np.max(np.abs(got_u - u)) <= 1e-9, outputs


def test_rearm_after_a_safety_alarm_and_reset_without_restarting_a_process(started):
    from std_srvs.srv import Trigger

    namespace = f"rearm_{os.getpid()}"
    env = ros_env(DOMAIN_ID)
    processes = start_loop(started, namespace, env, safety_limit="60.0", running="false")
    plant = f"/{namespace}/plant"
    offline = run_experiment(EXPERIMENT)
    with ros_context(DOMAIN_ID) as context:
        cli = Cli(context)
        try:
            watch = Watch(cli, namespace)
            start_when_watched(cli, namespace)
            assert wait_until(lambda: any(s.level == s.ERROR for s in watch.statuses), 120, spin=cli.spin), \
                {n: p.output() for n, p in processes.items()}
            alarm = next(s for s in watch.statuses if s.level == s.ERROR)
            assert "beyond safety_limit 60.0" in alarm.message
            watch.quiet(1.0)
            stopped_at = watch.last()
            assert stopped_at < EXPERIMENT.steps
            assert cli.param_set(plant, safety_limit=1e7)[0].successful
            answer = cli.service_call(f"{plant}/start", Trigger)
            assert answer.success, answer.message
            assert wait_until(lambda: watch.last() >= EXPERIMENT.steps, 120, spin=cli.spin), watch.last()
            assert any("re-armed" in s.message for s in watch.statuses)
            watch.every_sample(EXPERIMENT.steps)
            first = np.array([watch.y[k] for k in range(EXPERIMENT.steps + 1)])
            watch.y.clear(), watch.u.clear()
            answer = cli.service_call(f"{plant}/reset", Trigger)
            assert answer.success, answer.message
            assert wait_until(lambda: watch.last() >= EXPERIMENT.steps, 120, spin=cli.spin), watch.last()
            watch.every_sample(EXPERIMENT.steps)
            second = np.array([watch.y[k] for k in range(EXPERIMENT.steps + 1)])
            u = np.array([watch.u[k] for k in range(EXPERIMENT.steps + 1)])
        finally:
            cli.close()
    assert all(p.alive() for p in processes.values())
    outputs = stop_loop(processes)
    assert np.max(np.abs(first - offline.x[:, 2])) <= 1e-9, outputs      # the alarm lost no step
    assert np.max(np.abs(second - offline.x[:, 2])) <= 1e-9, outputs     # the reset run is the experiment again
    assert np.max(np.abs(u - offline.u)) <= 1e-9


def test_hand_started_namespaced_loops_keep_their_clocks_apart_and_a_shared_clock_is_refused(started):
    env = ros_env(DOMAIN_ID)
    session = os.getpid()
    loops = {ns: start_loop(started, ns, env, running="false") for ns in (f"r1_{session}", f"r2_{session}")}
    offline = run_experiment(EXPERIMENT)
    with ros_context(DOMAIN_ID) as context:
        cli = Cli(context)
        try:
            watches = {ns: Watch(cli, ns) for ns in loops}
            for ns in loops:
                start_when_watched(cli, ns)
            assert wait_until(lambda: all(w.last() >= EXPERIMENT.steps for w in watches.values()), 600,
                              spin=cli.spin), {ns: w.last() for ns, w in watches.items()}
            assert cli.node.count_publishers("/clock") == 0
            assert all(cli.node.count_publishers(f"/{ns}/clock") == 1 for ns in loops)
            for ns, watch in watches.items():
                watch.every_sample(EXPERIMENT.steps)
                y = np.array([watch.y[k] for k in range(EXPERIMENT.steps + 1)])
                assert np.max(np.abs(y - offline.x[:, 2])) <= 1e-9, ns
            shared = {ns: start(started, ["plant", "--ros-args", "-r", f"__ns:=/{ns}", "-r",
                                          f"/clock:=/shared_{session}/clock"], env)
                      for ns in (f"r3_{session}", f"r4_{session}")}
            clash = Watch(cli, f"r3_{session}")
            assert wait_until(lambda: any(s.level == s.ERROR for s in clash.statuses), 60, spin=cli.spin)
            error = next(s for s in clash.statuses if s.level == s.ERROR)
            assert f"2 publishers on /shared_{session}/clock: another loop publishes sim time" in error.message
            stop_loop(shared)
        finally:
            cli.close()
    for processes in loops.values():
        stop_loop(processes)


def test_realtime_nan_and_misnamed_control_input_keep_the_failsafe_and_cli_disturbance_is_taken(started):
    from sensor_msgs.msg import JointState

    namespace = f"failsafe_{os.getpid()}"
    env = ros_env(DOMAIN_ID)
    plant = start(started, ["plant", "--ros-args", "-r", f"__ns:=/{namespace}", "-p", "lockstep:=false",
                            "-p", "controller_timeout:=0.5", "-p", "end_time:=.inf"], env)
    with ros_context(DOMAIN_ID) as context:
        cli = Cli(context)
        try:
            watch = Watch(cli, namespace)
            u_pub = cli.topic_publisher(JointState, f"/{namespace}/control_input")
            d_pub = cli.topic_publisher(JointState, f"/{namespace}/disturbance")
            assert wait_until(lambda: u_pub.get_subscription_count() == 2 and d_pub.get_subscription_count() == 1,
                              60, spin=cli.spin), plant.output()

            def send(seconds, message, until=None):
                """
                Send message every 50 ms (as `ros2 topic pub -r 20`) for seconds, reading what comes in between.

                With ``until``, go on past seconds until it holds (at most 60 s: a loaded machine delivers the
                diagnostics late); return whether it held.
                """
                start = time.monotonic()
                while time.monotonic() < start + seconds or (until is not None and not until()
                                                             and time.monotonic() < start + 60.0):
                    u_pub.publish(message)
                    tick = time.monotonic() + 0.05
                    while time.monotonic() < tick:
                        cli.spin(0.01)
                return until is None or until()

            def level_messages():
                return [(s.level, s.message) for s in watch.statuses]

            def counts():
                return {kv.key: int(kv.value) for s in watch.statuses for kv in s.values if kv.value.isdigit()}

            assert send(1.0, JointState(name=["u"], position=[0.9]),     # (a fail-safe before it ends: "back")
                        until=lambda: watch.statuses and watch.statuses[-1].level == watch.statuses[-1].OK), \
                level_messages()
            watch.statuses.clear()
            assert send(2.0, JointState(name=["u"], position=[math.nan]),
                        until=lambda: any("fail-safe u = 0.0" in m for _, m in level_messages())), level_messages()
            engaged = max(watch.y)
            watch.statuses.clear()
            send(1.5, JointState(name=["temperature"], position=[0.9]))
            assert send(1.0, JointState(position=[math.nan]),
                        until=lambda: counts().get("rejected_control_input_misnamed", 0) > 0
                        and counts().get("rejected_control_input_nonfinite", 0) > 0), counts()
            assert not any("back" in m for _, m in level_messages()), level_messages()
            held = max(watch.y)
            params = ReactorParameters()
            for k in range(engaged, held):    # every step under the fail-safe u = 0, none with the last u 0.9
                assert watch.y[k + 1] == pytest.approx(rk4_step(np.array([0.0, 0.0, watch.y[k]]), 0.0, 0.0, H,
                                                                params)[2], abs=1e-12), k
            d_pub.publish(JointState(name=["d"], position=[50.0]))        # a default `ros2 topic pub` is taken
            assert send(1.0, JointState(name=["u"], position=[0.0]),
                        until=lambda: any("back" in m for _, m in level_messages())), level_messages()
            k = max(watch.y)
            assert send(1.0, JointState(name=["u"], position=[0.0]),
                        until=lambda: watch.y[max(watch.y)] > watch.y[k] + 10.0), \
                "the disturbance d = 50 °C/s was not applied"
        finally:
            cli.close()
    plant.kill_group()
    assert plant.popen.returncode == 0, plant.output()
