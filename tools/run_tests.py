"""
The suite, one pytest process per test file, and its totals in two closing lines (plain, then as pytest).

Each file gets a process of its own so that what one file leaves in its process (rclpy contexts, Fast DDS
participants, a teardown thread that never returns, environment variables) cannot reach the next one.
Arguments are passed to every pytest run; test files among them (tests/test_*.py, with or without ::node ids)
choose the files.
"""
from __future__ import annotations

import re
import subprocess
import sys
import time
from pathlib import Path

TESTS = Path(__file__).resolve().parent.parent / "tests"
COUNTS = ("passed", "failed", "errors", "skipped", "deselected")
NO_TESTS_COLLECTED = 5


def chosen_files(arguments: list[str]) -> tuple[list[str], list[str]]:
    """(test files or node ids named in the arguments, or every tests/test_*.py; the other arguments)."""
    named = [a for a in arguments if a.split("::")[0].endswith(".py") and Path(a.split("::")[0]).is_file()]
    others = [a for a in arguments if a not in named]
    return named or sorted(str(p.relative_to(TESTS.parent)) for p in TESTS.glob("test_*.py")), others


def counts_of(closing_line: str) -> dict:
    """Return pytest's closing line ('3 passed, 1 skipped in 2.0s') as {count name: number}."""
    found = {name: 0 for name in COUNTS}
    for number, name in re.findall(r"(\d+) (passed|failed|errors?|skipped|deselected)", closing_line):
        found["errors" if name.startswith("error") else name] += int(number)
    return found


def pytest_closing_line(passed: int, failed: int, skipped: int, seconds: float) -> str:
    """Return the totals in the form of pytest's own last line, which CI reads to count the tests that ran."""
    parts = [f"{failed} failed"] if failed else []
    parts.append(f"{passed} passed")
    if skipped:
        parts.append(f"{skipped} skipped")
    return f"{'=' * 20} {', '.join(parts)} in {seconds:.2f}s {'=' * 20}"


def main(arguments: list[str]) -> int:
    files, options = chosen_files(arguments)
    totals = {name: 0 for name in COUNTS}
    broken = []
    start = time.monotonic()
    for path in files:
        run = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", path, *options],
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        lines = run.stdout.rstrip().splitlines()
        closing = lines[-1] if lines else ""
        counts = counts_of(closing)
        for name in COUNTS:
            totals[name] += counts[name]
        if run.returncode not in (0, NO_TESTS_COLLECTED) or counts["failed"] or counts["errors"]:
            broken.append(path)
            print(run.stdout, flush=True)
            if not (counts["failed"] or counts["errors"]):
                totals["errors"] += 1
        else:
            print(f"{path}: {closing.strip('= ')}", flush=True)
    elapsed = time.monotonic() - start
    if broken:
        print(f"files with failures: {' '.join(broken)}")
    failed = totals["failed"] + totals["errors"]
    print(f"{len(files)} files in {elapsed:.0f} s")
    print(f"suite: {totals['passed']} passed, {failed} failed, {totals['skipped']} skipped")
    print(pytest_closing_line(totals["passed"], failed, totals["skipped"], elapsed))
    return 1 if broken else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
