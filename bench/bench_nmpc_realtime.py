"""
The yield NMPC in the node graph in real time: does it meet its deadlines while the plant keeps stepping.

    python bench/bench_nmpc_realtime.py [--real-time-factor 30] [--h 0.5] [--duration 3600] [--domain-id 195]

config/nmpc_kelvin.yaml (one batch hour, a move every 60 s) run by `reactor-sim run`'s Graph in real time:
the plant steps every h / F wall seconds with the latest u it has (F the real-time factor), the nmpc node
answers each sample and solves at every period. The runner's monitor node also takes the arrival time of
every control_input and controller_state; the latency of sample k is the arrival of its answer minus the
arrival of its reading (both at the monitor). Two deadlines, counted:

- the NMPC's own: the move of a solve must be out before the next solve is due (period / F wall s); a
  solve that misses it has let a whole move period pass on the previous move;
- a sample's: the answer must be out before the plant's next step (h / F); a solve sample misses it
  whenever the solve takes longer than h / F (the plant holds the previous move that long: the move lands
  ⌈latency·F/h⌉ samples late, printed in sim seconds).

Also counted: solver fallbacks (controller_state), samples never answered, fail-safe episodes of the plant
(controller silent longer than its controller_timeout). C_B(t_f) is compared with the offline run of the
same experiment (lockstep: no latency). The load average is printed: the figures depend on it.
"""
from __future__ import annotations

import argparse
import faulthandler
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DOMAIN_ID = 195


def measured_graph(experiment, namespace: str, domain_id: int):
    """Return a real-time Graph whose monitor also records when each control_input and controller_state arrives."""
    from sensor_msgs.msg import JointState

    from reactor_sim.ros.qos import SAMPLE_QOS
    from reactor_sim.ros.stamps import stamp_ns
    from reactor_sim.tools.monitor import Monitor
    from reactor_sim.tools.runner import Graph

    class DeadlineMonitor(Monitor):
        def create_node(self, context):
            node = super().create_node(context)
            size, h_ns = len(self.samples.t), self.experiment.h * 1e9
            self.answered_at = np.full(size, np.nan)
            self.state = np.full((size, 4), np.nan)

            def index(msg) -> int:
                k = round(stamp_ns(msg.header.stamp) / h_ns)
                return k if 0 <= k < size else -1

            def on_control_input(msg):
                k = index(msg)
                if k >= 0 and math.isnan(self.answered_at[k]):
                    self.answered_at[k] = time.monotonic()

            def on_controller_state(msg):
                k = index(msg)
                if k >= 0 and len(msg.position) == 4:
                    self.state[k] = msg.position

            node.create_subscription(JointState, "control_input", on_control_input, SAMPLE_QOS)
            node.create_subscription(JointState, "controller_state", on_controller_state, SAMPLE_QOS)
            return node

    class DeadlineGraph(Graph):
        MONITOR = DeadlineMonitor

    return DeadlineGraph(experiment, "realtime", namespace, domain_id, full_record=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument("--experiment", default=str(ROOT / "config" / "nmpc_kelvin.yaml"))
    parser.add_argument("--real-time-factor", type=float, default=30.0)
    parser.add_argument("--h", type=float, default=0.5, help="plant sample time, s (default 0.5)")
    parser.add_argument("--duration", type=float, help="s of sim time (default: the file's, one batch hour)")
    parser.add_argument("--domain-id", type=int, default=DEFAULT_DOMAIN_ID)
    args = parser.parse_args()

    from reactor_control.loop.experiment import load_experiment
    from reactor_control.loop.nmpc_simulation import run_nmpc
    from reactor_sim.tools.processes import graph_environment

    env = graph_environment(args.domain_id)
    os.environ.update(ROS_DOMAIN_ID=env["ROS_DOMAIN_ID"], AMENT_PREFIX_PATH=env["AMENT_PREFIX_PATH"],
                      ROS_AUTOMATIC_DISCOVERY_RANGE=env["ROS_AUTOMATIC_DISCOVERY_RANGE"])
    experiment = load_experiment(args.experiment)
    experiment = experiment.with_changes(h=args.h, real_time_factor=args.real_time_factor,
                                         duration=args.duration or experiment.duration, mode="realtime")
    factor, h, period = experiment.real_time_factor, experiment.h, experiment.nmpc.period
    print(f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at the start; {experiment.name}: "
          f"{experiment.duration:g} s of sim time at h = {h:g} s, real_time_factor {factor:g} "
          f"({experiment.duration / factor:.0f} s wall; plant step every {h / factor * 1e3:.1f} ms, NMPC period "
          f"{period:g} s = {period / factor:.2f} s wall)", flush=True)

    graph = measured_graph(experiment, "bench_nmpc_realtime", args.domain_id)
    samples = graph.run()
    load_end = os.getloadavg()[0]
    every = round(period / h)
    solve_samples = np.arange(0, len(samples.t), every)
    solve_samples = solve_samples[samples.t[solve_samples] < experiment.nmpc.batch_end - 1e-9]
    latency = graph.monitor.answered_at - samples.arrival
    answered = ~np.isnan(latency)
    solve_latency = latency[solve_samples]
    between = np.setdiff1d(np.flatnonzero(answered), solve_samples)
    solve_times = graph.monitor.state[solve_samples, 0]
    fallbacks = int(np.nanmax(graph.monitor.state[:, 2])) if np.any(~np.isnan(graph.monitor.state[:, 2])) else None
    missed_solve = int(np.sum(~(solve_latency <= period / factor)))
    missed_between = int(np.sum(latency[between] > h / factor))
    late_samples = np.ceil(solve_latency[~np.isnan(solve_latency)] * factor / h)

    offline, _ = run_nmpc(experiment.with_changes(mode="lockstep"))
    c_b_graph = samples.x[~np.isnan(samples.x[:, 1]), 1][-1]
    print(f"{len(solve_samples)} solves: solve time (node, CPU-bounded IPOPT) "
          f"p50 {np.nanpercentile(solve_times, 50) * 1e3:.0f} ms, "
          f"p99 {np.nanpercentile(solve_times, 99) * 1e3:.0f} ms, max {np.nanmax(solve_times) * 1e3:.0f} ms; "
          f"solver fallbacks {fallbacks}")
    print(f"move latency (reading at the monitor -> answer at the monitor) p50 "
          f"{np.nanpercentile(solve_latency, 50) * 1e3:.0f} ms, "
          f"p99 {np.nanpercentile(solve_latency, 99) * 1e3:.0f} ms, "
          f"max {np.nanmax(solve_latency) * 1e3:.0f} ms wall")
    print(f"NMPC deadline (move out within the period, {period / factor * 1e3:.0f} ms wall): missed {missed_solve} "
          f"of {len(solve_samples)}")
    print(f"sample deadline (answer before the plant's next step, {h / factor * 1e3:.1f} ms wall): solves late "
          f"{int(np.sum(late_samples > 1))} of {len(solve_samples)} (the move lands p50 "
          f"{np.percentile(late_samples, 50) * h:g} s, max {late_samples.max() * h:g} s of sim time late); "
          f"between solves missed {missed_between} of {len(between)} (latency p50 "
          f"{np.percentile(latency[between], 50) * 1e3:.2f} ms, "
          f"p99 {np.percentile(latency[between], 99) * 1e3:.2f} ms)")
    print(f"samples never answered: {int(np.sum(~answered))} of {len(samples.t)}; plant fail-safe episodes: "
          f"{graph.monitor.failsafe_engaged}; faults: {graph.faults or 'none'}")
    print(f"C_B(t_f): real-time graph {c_b_graph:.6f}, offline (no latency) {offline.x[-1, 1]:.6f} "
          f"({100 * (c_b_graph / offline.x[-1, 1] - 1):+.3f} %); load average at the end {load_end:.1f}")
    return 0


if __name__ == "__main__":
    faulthandler.dump_traceback_later(900, exit=True)   # a stuck DDS shutdown shows where, instead of hanging
    sys.exit(main())
