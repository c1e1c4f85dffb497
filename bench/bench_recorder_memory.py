"""Recorder memory over a long run: `reactor-sim run` of the one-hour exponential trajectory (lockstep,
72001 samples) with --bag; the recorder's RSS is sampled every 0.2 s with the bag's size on disk, and the
peak RSS is printed at 10 % and at 100 % of the run (progress = bag size / final bag size: the recorder
flushes every second, so the file grows with the samples), with the message counts of the bag.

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

from reactor_sim.bag import open_reader  # noqa: E402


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
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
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
    at_10 = next(i for i, (_, _, size) in enumerate(samples) if size >= 0.1 * final_size)
    peak_10 = max(rss for _, rss, _ in samples[:at_10 + 1])
    peak_100 = max(rss for _, rss, _ in samples)
    reader = open_reader(bag)
    counts = {c.topic: c.msgcount for c in reader.connections}
    reader.close()
    print(output.strip())
    print(f"experiment: {args.experiment}; run took {samples[-1][0]:.1f} s wall; bag {final_size / 1e6:.1f} MB")
    print(f"recorder peak RSS at  10 % of the run ({samples[at_10][0]:6.1f} s): {peak_10 / 2**20:7.1f} MiB")
    print(f"recorder peak RSS at 100 % of the run ({samples[-1][0]:6.1f} s): {peak_100 / 2**20:7.1f} MiB")
    print(f"ratio 100 % / 10 %: {peak_100 / peak_10:.3f}")
    for topic, count in counts.items():
        print(f"  {topic:<50} {count:>7} messages")
    return 0


if __name__ == "__main__":
    sys.exit(main())
