"""
Recorder memory over a long run.

`reactor-sim run` of the one-hour exponential trajectory (lockstep, 72001 samples) with --bag; the recorder's RSS is
sampled every 0.2 s with the bag's size on disk, and the peak RSS is printed at 10 %, 50 % and 100 % of the run
(progress = bag size / final bag size: the recorder flushes every second, so the file grows with the samples), with the
message counts of the bag.

    python bench/bench_recorder_memory.py [--experiment FILE] [--domain-id 40] [--keep DIR]
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from reactor_sim.tools.bag import open_reader  # noqa: E402


def environment(domain_id: int) -> dict:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    prefix = sys.prefix
    if prefix not in env.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        env["AMENT_PREFIX_PATH"] = os.pathsep.join(p for p in (prefix, env.get("AMENT_PREFIX_PATH")) if p)
    env["PATH"] = f"{Path(prefix) / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    return env


def find_recorder(runner: psutil.Process):
    for child in runner.children(recursive=True):
        try:
            if any(Path(part).name == "recorder" for part in child.cmdline()[:2]):
                return child
        except psutil.Error:
            continue
    return None


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument("--experiment", default=str(ROOT / "config" / "exponential_trajectory_kelvin.yaml"))
    parser.add_argument("--domain-id", type=int, default=40)
    parser.add_argument("--keep", metavar="DIR", help="write the bag here (default: a temporary directory)")
    args = parser.parse_args()

    workdir = tempfile.TemporaryDirectory()
    bag = Path(args.keep) if args.keep else Path(workdir.name) / "bag"
    command = [str(Path(sys.prefix) / "bin" / "reactor-sim"), "run", args.experiment, "--bag", str(bag)]
    started = time.monotonic()
    runner = subprocess.Popen(command, env=environment(args.domain_id), stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, start_new_session=True, text=True)
    samples = []  # (wall s, recorder RSS bytes, mcap bytes)
    recorder = None
    try:
        parent = psutil.Process(runner.pid)
        while runner.poll() is None:
            if recorder is None:
                recorder = find_recorder(parent)
            if recorder is not None:
                try:
                    rss = recorder.memory_info().rss
                except psutil.Error:
                    rss = None
                size = sum(p.stat().st_size for p in bag.glob("*.mcap")) if bag.is_dir() else 0
                if rss is not None:
                    samples.append((time.monotonic() - started, rss, size))
            time.sleep(0.2)
    finally:
        if runner.poll() is None:
            os.killpg(runner.pid, signal.SIGINT)
            runner.wait(timeout=30)
    output = runner.stdout.read()
    if runner.returncode != 0 or not samples:
        print(f"run failed (exit {runner.returncode}):\n{output}")
        return 1
    final_size = sum(p.stat().st_size for p in bag.glob("*.mcap"))

    def peak_until(fraction: float):
        last = next(i for i, (_, _, size) in enumerate(samples) if size >= fraction * final_size)
        return samples[last][0], max(rss for _, rss, _ in samples[:last + 1])

    reader = open_reader(bag)
    counts = {}
    for connection in reader.connections:
        log_times = [log_time for _, log_time, _ in reader.messages(connections=[connection])]
        counts[connection.topic] = (len(log_times), len(set(log_times)))
    reader.close()
    print(output.strip())
    print(f"experiment: {args.experiment}; run took {samples[-1][0]:.1f} s wall; bag {final_size / 1e6:.1f} MB")
    peaks = {}
    for fraction in (0.1, 0.5, 1.0):
        at, peaks[fraction] = peak_until(fraction)
        print(f"recorder peak RSS at {fraction:4.0%} of the run ({at:6.1f} s): {peaks[fraction] / 2**20:7.1f} MiB")
    print(f"ratio 100 % / 10 %: {peaks[1.0] / peaks[0.1]:.3f}")
    print("messages per topic (distinct log times = distinct samples, on the sim-time axis):")
    for topic, (count, distinct) in counts.items():
        print(f"  {topic:<50} {count:>7} messages, {distinct:>6} distinct")
    return 0


if __name__ == "__main__":
    sys.exit(main())
