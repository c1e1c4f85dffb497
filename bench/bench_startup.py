"""
Start-up times, cold (empty numba cache) and warm (cache filled by the cold run), measured in one run.

0. issue 22's bars: `python -X importtime -c "import reactor_control.loop.interface"` (and reactor_sim.ros.stamps),
   the cumulative import time of the module (wall) and the CPU time of the import, medians of --repeat, against
   50 ms; and, beside the warm `simulate` against its bar of 0.5 s, `python -c pass` (its floor) and numba's own
   start (import numba and the target context every first call of cached machine code refreshes:
   numba.core.registry.cpu_target; what a single-lane run interpreted, reactor_sim.jit, does without), each the
   median of --repeat new processes;
1. `reactor-sim simulate config/pid_setpoint.yaml`: wall time of the whole command (a new process);
2. the plant node: from process start to its first `temperature` sample received by a subscriber;
3. the controller node: from process start to its first `control_input` answering a `temperature` sample.

Each is run once against its own empty cache directory (NUMBA_CACHE_DIR = a new temporary directory: what a
fresh install sees) and then --repeat times against the cache that run filled (the median is printed). Beside
each wall time is the CPU time (user + system) of the process (a node's until it has exited after its first
sample): on a shared machine the wall time waits for a core, the CPU time is the start's own cost.
The nodes run in real time (lockstep:=false), so the first sample after discovery is what is timed.

    python bench/bench_startup.py [--repeat 3] [--domain-id 110] [--source DIR] [--no-nodes]

--source runs another checkout of the package (PYTHONPATH=DIR), e.g. an older commit, for a before/after.
Runs ROS processes: start it through `isolated` on a shared machine.
"""
from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NODE_MAIN = "import sys; from {module} import main; sys.exit(main())"
NODE_MODULES = {"plant": "reactor_sim.nodes.plant", "controller": "reactor_sim.nodes.controller"}
TIMEOUT_S = 120.0
IMPORT_BAR_MS = 50.0
SIMULATE_BAR_S = 0.5
#: what any process pays before its first call of cached numba code
NUMBA_START = "import numba; from numba.core.registry import cpu_target; cpu_target.target_context.refresh()"


def environment(source: Path, cache_dir: str, domain_id: int) -> dict:
    env = dict(os.environ)
    env.update(PYTHONPATH=str(source), NUMBA_CACHE_DIR=cache_dir, ROS_DOMAIN_ID=str(domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    return env


def children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def with_cpu(measure):
    """(wall s, CPU s of the processes it started and waited for) of one measurement."""
    cpu = children_cpu()
    wall = measure()
    return wall, children_cpu() - cpu


def process_time(command: list[str], source: Path, env: dict | None = None) -> float:
    """Wall seconds of a command run as a new process."""
    started = time.perf_counter()
    subprocess.run(command, env=env or {**os.environ, "PYTHONPATH": str(source)}, cwd=source, check=True,
                   stdout=subprocess.DEVNULL)
    return time.perf_counter() - started


def simulate_time(env: dict, source: Path) -> float:
    return process_time([sys.executable, "-m", "reactor_sim.tools.cli", "simulate",
                         str(source / "config" / "pid_setpoint.yaml")], source, env)


def import_cpu_ms(module: str, source: Path) -> float:
    """Return the CPU time of importing ``module`` in a new process, ms (what the load does not inflate)."""
    code = f"import time; started = time.process_time(); import {module}; print(time.process_time() - started)"
    run = subprocess.run([sys.executable, "-c", code], cwd=source, check=True, capture_output=True, text=True,
                         env={**os.environ, "PYTHONPATH": str(source)})
    return float(run.stdout) * 1000.0


def import_ms(module: str, source: Path) -> float:
    """Return the cumulative import time of ``module`` in a new process (python -X importtime), ms."""
    run = subprocess.run([sys.executable, "-X", "importtime", "-c", f"import {module}"], cwd=source, check=True,
                         capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(source)})
    line = next(line for line in reversed(run.stderr.splitlines()) if line.rstrip().endswith(f"| {module}"))
    return int(line.split("|")[1]) / 1000.0


def node_time(env: dict, node: str, source: Path) -> float:
    """Seconds from starting the node's process to its first sample (plant: temperature; controller: u)."""
    import rclpy
    from sensor_msgs.msg import JointState, Temperature

    from reactor_sim.ros.qos import SAMPLE_QOS

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(env["ROS_DOMAIN_ID"]))
    received = []
    try:
        probe = rclpy.create_node("startup_probe", context=context, enable_rosout=False)
        if node == "plant":
            probe.create_subscription(Temperature, "temperature", received.append, SAMPLE_QOS)
        else:
            probe.create_subscription(JointState, "control_input", received.append, SAMPLE_QOS)
            setpoint = probe.create_publisher(Temperature, "setpoint", SAMPLE_QOS)
            temperature = probe.create_publisher(Temperature, "temperature", SAMPLE_QOS)
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(probe)
        command = [sys.executable, "-c", NODE_MAIN.format(module=NODE_MODULES[node]), "--ros-args",
                   "-p", "lockstep:=false"]
        started = time.perf_counter()
        child = subprocess.Popen(command, env=env, cwd=source, start_new_session=True, stdout=subprocess.DEVNULL)
        try:
            while not received:
                if node == "controller":     # both inputs until the node has matched and answers
                    setpoint.publish(Temperature(temperature=50.0))
                    temperature.publish(Temperature(temperature=25.0))
                executor.spin_once(timeout_sec=0.005)
                if time.perf_counter() - started > TIMEOUT_S or child.poll() is not None:
                    raise RuntimeError(f"{node}: no first sample within {TIMEOUT_S} s (exit {child.poll()})")
            return time.perf_counter() - started
        finally:
            os.killpg(child.pid, 2)
            child.wait(timeout=20)
            executor.shutdown()
    finally:
        rclpy.try_shutdown(context=context)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="warm runs of each (median printed)")
    parser.add_argument("--domain-id", type=int, default=110)
    parser.add_argument("--source", type=Path, default=ROOT, help="checkout to run (PYTHONPATH)")
    parser.add_argument("--no-nodes", action="store_true", help="only the commands, no ROS node")
    args = parser.parse_args()
    source = args.source.resolve()
    print(f"source {source}; {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at the start")
    measures = {"reactor-sim simulate config/pid_setpoint.yaml": lambda env: simulate_time(env, source),
                "plant node to first temperature": lambda env: node_time(env, "plant", source),
                "controller node to first control_input": lambda env: node_time(env, "controller", source)}
    for module in ("reactor_control.loop.interface", "reactor_sim.ros.stamps"):
        cumulative = statistics.median(import_ms(module, source) for _ in range(args.repeat))
        cpu = statistics.median(import_cpu_ms(module, source) for _ in range(args.repeat))
        print(f"python -X importtime -c 'import {module}': {cumulative:6.1f} ms cumulative, CPU {cpu:5.1f} ms "
              f"(medians of {args.repeat}): {cumulative / IMPORT_BAR_MS:.2f} x the bar of {IMPORT_BAR_MS:g} ms",
              flush=True)
    floors = {"python -c pass": "pass", "numba's own start (import, target context)": NUMBA_START}
    for name, code in floors.items():
        runs = [with_cpu(lambda: process_time([sys.executable, "-c", code], source)) for _ in range(args.repeat)]
        wall, cpu = (statistics.median(column) for column in zip(*runs))
        print(f"{name:40s} {wall:6.2f} s (CPU {cpu:5.2f} s; medians of {args.repeat})", flush=True)
    if args.no_nodes:
        measures = {name: measure for name, measure in measures.items() if name.startswith("reactor-sim")}
    for name, measure in measures.items():
        with tempfile.TemporaryDirectory(prefix="numba_cache_") as cache_dir:   # a fresh install's empty cache
            env = environment(source, cache_dir, args.domain_id)
            cold, cold_cpu = with_cpu(lambda: measure(env))
            warm = [with_cpu(lambda: measure(env)) for _ in range(args.repeat)]
        warm_wall, warm_cpu = (statistics.median(column) for column in zip(*warm))
        print(f"{name:40s} cold {cold:6.2f} s (CPU {cold_cpu:5.2f} s)   warm {warm_wall:6.2f} s (CPU {warm_cpu:5.2f} s;"
              f" medians of {args.repeat})", flush=True)
        if name.startswith("reactor-sim simulate"):
            print(f"  warm simulate: {warm_wall / SIMULATE_BAR_S:.2f} x the bar of {SIMULATE_BAR_S:g} s")
    print(f"load average {os.getloadavg()[0]:.1f} at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
