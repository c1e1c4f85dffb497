"""
Benchmark of the node graph, measured in one run on this machine.

1. the ceiling: round trips per second of a bare rclpy ping-pong between two processes (JointState,
   the graph's sample QoS), once with SingleThreadedExecutor and, before each lockstep run, with EventsExecutor on
   both sides;
2. lockstep closed-loop steps per second of the 4000-step thesis experiment through the graph
   (plant, controller, setpoint, disturbance processes and the runner's monitor), ``--repeat`` times (default 3)
   interleaved with the EventsExecutor ping-pong, and the ratio of the medians (and the range pair by pair; a
   2-second run on a shared machine varies by some 10 %); the CPU time per step of each process over the run
   (user + system, from the plant's start to the last sample at the monitor; median over the runs), and of the
   ping-pong's two processes per round trip; the deliveries of a step, read from the running graph (every reader
   matched to each topic, rclpy's time sources included; each sample topic carries one message per step, /clock
   one every CLOCK_INTERVAL samples), and for each process the messages it sends and takes per step and its CPU
   per step and per message, beside the ping-pong's CPU per message (a quarter of both sides' CPU per round
   trip: each side sends one message and takes one);
3. real time: the loop period's jitter |period − h| (p50, p99) of the temperature samples over a 30 s run.

    python bench/bench_graph.py [--quick] [--repeat 3] [--domain-id N] [--experiment config/pid_setpoint.yaml]
"""
from __future__ import annotations

import argparse
import faulthandler
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DOMAIN_ID = 29


def executor_class(name: str):
    from rclpy.executors import SingleThreadedExecutor

    from reactor_sim.ros.rclpy_adapter import EventsExecutor

    return {"single_threaded": SingleThreadedExecutor, "events": EventsExecutor}[name]


def endpoints(node, topic_out: str, topic_in: str, callback):
    """Return a JointState publisher and subscription with the graph's sample QoS."""
    from sensor_msgs.msg import JointState

    from reactor_sim.ros.qos import SAMPLE_QOS

    publisher = node.create_publisher(JointState, topic_out, SAMPLE_QOS)
    node.create_subscription(JointState, topic_in, callback, SAMPLE_QOS)
    return publisher


def pong(round_trips: int, executor_name: str) -> None:
    """
    Run the echoing side of the ping-pong.

    Answers every `ping` on `pong` with the same message, until it has answered the last timed one (position round_trips
    − 1; warm-up pings carry −1, however many were sent).
    """
    import rclpy
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = rclpy.create_node("pong", enable_rosout=False)
    answered = [-1.0]
    reply = JointState(name=["u"], position=[0.0])

    def on_ping(msg):
        reply.header.stamp.sec, reply.header.stamp.nanosec = msg.header.stamp.sec, msg.header.stamp.nanosec
        reply.position[0] = msg.position[0]
        publisher.publish(reply)
        answered[0] = msg.position[0]

    publisher = endpoints(node, "pong", "ping", on_ping)
    executor = executor_class(executor_name)()
    executor.add_node(node)
    while answered[0] < round_trips - 1 and rclpy.ok():
        executor.spin_once(timeout_sec=1.0)
    node.destroy_node()
    rclpy.try_shutdown()


def ping_pong(round_trips: int, env: dict, executor_name: str) -> float:
    """Round trips per second between this process and a pong process, both spinning executor_name."""
    import rclpy
    from sensor_msgs.msg import JointState

    child = subprocess.Popen([sys.executable, __file__, "--pong", str(round_trips), "--executor", executor_name],
                             env=env, start_new_session=True)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(env["ROS_DOMAIN_ID"]))
    try:
        node = rclpy.create_node("ping", context=context, enable_rosout=False)
        msg = JointState(name=["u"], position=[-1.0])
        received = [0]

        def on_pong(answer):
            if answer.position[0] >= 0.0:          # a timed round trip, not a warm-up echo
                received[0] += 1

        warmed_up = [False]
        publisher = endpoints(node, "ping", "pong", lambda m: (on_pong(m), warmed_up.__setitem__(0, True)))
        executor = executor_class(executor_name)(context=context)
        executor.add_node(node)
        while node.count_subscribers("ping") < 1 or node.count_publishers("pong") < 1:
            executor.spin_once(timeout_sec=0.05)
        publisher.publish(msg)          # warm-up round trip (discovery may still be completing)
        while not warmed_up[0]:
            executor.spin_once(timeout_sec=0.05)
            if not warmed_up[0]:
                publisher.publish(msg)
        cpu_start = (process_cpu_s(os.getpid()), process_cpu_s(child.pid))
        start = time.perf_counter()
        for k in range(round_trips):
            msg.position[0] = float(k)
            publisher.publish(msg)
            while received[0] <= k:
                executor.spin_once(timeout_sec=1.0)
        elapsed = time.perf_counter() - start
        cpu = (process_cpu_s(os.getpid()) - cpu_start[0], process_cpu_s(child.pid) - cpu_start[1])
        executor.shutdown()
        node.destroy_node()
        return round_trips / elapsed, [value / round_trips for value in cpu]
    finally:
        rclpy.try_shutdown(context=context)
        child.wait(timeout=10)


def process_cpu_s(pid: int) -> float:
    import psutil

    times = psutil.Process(pid).cpu_times()
    return times.user + times.system


LOOP_TOPICS = ("temperature", "true_temperature", "concentrations", "/clock", "setpoint", "disturbance",
               "control_input", "controller_state")


def deliveries(node, namespace: str) -> dict:
    """{topic: (publisher node names, reader node names with one entry per matched reader)} of the loop."""
    found = {}
    for topic in LOOP_TOPICS:
        name = f"/{namespace}/{topic.lstrip('/')}"
        found[topic] = ([info.node_name for info in node.get_publishers_info_by_topic(name)],
                        sorted(info.node_name for info in node.get_subscriptions_info_by_topic(name)))
    return found


def print_deliveries(found: dict, cpu: dict, steps: int, message_cpu_s: float) -> None:
    """
    Print the step's deliveries and each process's messages out/in and CPU per step.

    Per process, messages out/in per step against its CPU per step (/clock ticks every CLOCK_INTERVAL samples: that
    share of a message per step).
    """
    from reactor_control.loop.interface import CLOCK_INTERVAL

    print("deliveries per lockstep step (topic: publisher -> readers):")
    sent, taken = {}, {}
    for topic, (publishers, readers) in found.items():
        share = 1.0 / CLOCK_INTERVAL if topic == "/clock" else 1.0
        note = f"   (every {CLOCK_INTERVAL}th sample)" if topic == "/clock" else ""
        print(f"  {topic:17s} {', '.join(publishers) or '-'} -> {', '.join(readers) or 'no reader'}{note}")
        for publisher in publishers:      # a topic with no reader is not built (concentrations, controller_state)
            sent[publisher] = sent.get(publisher, 0) + (share if readers else 0.0)
        for reader in readers:
            taken[reader] = taken.get(reader, 0) + share
    print(f"  {sum(len(r) * (1.0 / CLOCK_INTERVAL if t == '/clock' else 1.0) for t, (_, r) in found.items()):g} "
          f"deliveries, {sum(sent.values()):g} messages sent per step")
    names = {"monitor (runner)": "run_monitor"}
    for process, seconds in cpu.items():
        node = names.get(process, process)
        messages = sent.get(node, 0) + taken.get(node, 0)
        per_step = seconds / steps
        print(f"  {process:17s} sends {sent.get(node, 0):g}, takes {taken.get(node, 0):g}: "
              f"CPU {per_step * 1e6:4.0f} us per step, {per_step / max(messages, 1) * 1e6:3.0f} us per message "
              f"(the ping-pong: "
              f"{message_cpu_s * 1e6:.0f} us)")


def graph_run(experiment, mode: str, namespace: str, domain_id: int):
    """Run the graph; (graph, samples, {process: CPU seconds from the plant's start to the last sample})."""
    from reactor_sim.tools.runner import Graph

    class MeasuredGraph(Graph):
        cpu_start = cpu_end = None
        found = None

        def cpu_times(self) -> dict:
            times = {child.name: process_cpu_s(child.popen.pid) for child in self.children}
            times["monitor (runner)"] = process_cpu_s(os.getpid())
            return times

        def poll(self, executor) -> None:
            if self.started_at is not None and self.cpu_start is None:
                self.cpu_start = self.cpu_times()
                self.found = deliveries(self.monitor.node, self.namespace)
            super().poll(executor)

        def complete(self) -> bool:
            done = super().complete()
            if done and self.cpu_end is None:
                self.cpu_end = self.cpu_times()
            return done

    graph = MeasuredGraph(experiment, mode, namespace, domain_id)
    samples = graph.run()
    cpu = {name: graph.cpu_end[name] - graph.cpu_start[name] for name in graph.cpu_start}
    return graph, samples, cpu


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter runs (ping-pong 2000, real time 5 s)")
    parser.add_argument("--domain-id", type=int, default=DEFAULT_DOMAIN_ID)
    parser.add_argument("--experiment", default=str(ROOT / "config" / "pid_setpoint.yaml"))
    parser.add_argument("--repeat", type=int, default=3,
                        help="ping-pong and lockstep run pairs, interleaved; the medians are compared")
    parser.add_argument("--pong", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--executor", default="single_threaded", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.pong:
        pong(args.pong, args.executor)
        return 0

    from reactor_control.loop.experiment import load_experiment
    from reactor_sim.tools.processes import graph_environment
    from reactor_control.loop.simulate import run_experiment

    env = graph_environment(args.domain_id)
    os.environ.update(ROS_DOMAIN_ID=env["ROS_DOMAIN_ID"], AMENT_PREFIX_PATH=env["AMENT_PREFIX_PATH"],
                      ROS_AUTOMATIC_DISCOVERY_RANGE=env["ROS_AUTOMATIC_DISCOVERY_RANGE"])
    experiment = load_experiment(args.experiment)

    print(f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at the start", flush=True)
    round_trips = 2000 if args.quick else 10000
    ceilings = {"single_threaded": [], "events": []}
    message_cpu = []
    rates, cpus, deviation = [], [], 0.0
    steps = experiment.steps
    offline = run_experiment(experiment)
    for repetition in range(args.repeat):
        for name in ("single_threaded", "events") if repetition == 0 else ("events",):
            ceiling, cpu = ping_pong(round_trips, env, name)
            ceilings[name].append(ceiling)
            if name == "events":
                message_cpu.append(sum(cpu) / 4.0)      # a round trip: two messages, each sent once and taken once
            print(f"ping-pong (2 processes, rclpy {name} executor): {ceiling:8.0f} round trips/s "
                  f"({round_trips} round trips); CPU per round trip: ping {cpu[0] * 1e6:.0f} us, pong "
                  f"{cpu[1] * 1e6:.0f} us", flush=True)
        graph, samples, cpu = graph_run(experiment, "lockstep", "bench_lockstep", args.domain_id)
        rates.append(steps / (graph.finished_at - graph.started_at))
        cpus.append(cpu)
        deviation = max(deviation, float(np.max(np.abs(samples.y - offline.y))))
        print(f"lockstep graph ({experiment.name}, {steps} steps, 4 node processes + monitor): {rates[-1]:8.0f} "
              f"steps/s, ratio to the ping-pong just before {rates[-1] / ceilings['events'][-1]:.2f}", flush=True)
    rate, events = float(np.median(rates)), float(np.median(ceilings["events"]))
    ratios = [r / c for r, c in zip(rates, ceilings["events"])]
    print(f"median of {args.repeat}: lockstep {rate:.0f} steps/s, EventsExecutor ping-pong {events:.0f} round trips/s; "
          f"max |dT| vs offline over all runs {deviation:.1e} °C")
    print(f"ratio lockstep / EventsExecutor ping-pong: {rate / events:.2f} (target >= 0.5; pair by pair "
          f"{min(ratios):.2f}-{max(ratios):.2f}); vs single_threaded {rate / ceilings['single_threaded'][0]:.2f}")
    cpu = {name: float(np.median([c[name] for c in cpus])) for name in cpus[0]}
    print("CPU time per lockstep step (median): " + ", ".join(f"{name} {value / steps * 1e6:.0f} us"
                                                              for name, value in cpu.items())
          + f"; total {sum(cpu.values()) / steps * 1e6:.0f} us over {len(cpu)} processes on {os.cpu_count()} cores")
    print_deliveries(graph.found, cpu, steps, float(np.median(message_cpu)))

    duration = 5.0 if args.quick else 30.0
    realtime = experiment.with_changes(duration=duration, real_time_factor=1.0)
    graph, samples, _ = graph_run(realtime, "realtime", "bench_realtime", args.domain_id)
    arrival = samples.arrival[~np.isnan(samples.arrival)]
    periods = np.diff(arrival)
    jitter = np.abs(periods - experiment.h) * 1e3
    print(f"real time ({duration:g} s at h = {experiment.h} s, {len(arrival)} of {realtime.steps + 1} samples "
          f"seen): period mean {periods.mean() * 1e3:.2f} ms, jitter p50 {np.percentile(jitter, 50):.2f} ms, "
          f"p99 {np.percentile(jitter, 99):.2f} ms, max {jitter.max():.2f} ms")
    return 0


if __name__ == "__main__":
    faulthandler.dump_traceback_later(600, exit=True)   # a stuck DDS shutdown shows where, instead of hanging
    sys.exit(main())
