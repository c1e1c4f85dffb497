"""main() of every node: init, start checks, spin on the EventsExecutor, stop on SIGINT/SIGTERM, exit code."""
from __future__ import annotations

import signal
import sys
import time

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.signals import SignalHandlerOptions

from reactor_sim.ros import start_checks
from reactor_sim.ros.discovery import localhost_by_default
from reactor_sim.ros.rclpy_adapter import EventsExecutor, RCLError

EXIT_USER_ERROR = 2


class NodeStartError(Exception):
    """
    A parameter value given at start that the node cannot run with (reported in one line, exit 2).

    ``parameter`` names it, so that the line names the params file that gave it; without, the message's
    leading name (a node's own '<name>=<value>: why') does.
    """

    def __init__(self, message: str, parameter: str | None = None):
        super().__init__(message)
        self.parameter = parameter


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
#: how often the spin loop of a node looks at the stop flag set by SIGINT/SIGTERM (s)
STOP_POLL_S = 0.1
#: how long a stopping node waits, in all, for its readers to acknowledge its samples (under the runner's
#: STOP_GRACE_S, so that it exits by itself before a SIGTERM)
DELIVER_S = 3.0


def ignore_stop_signals() -> None:
    """SIGINT and SIGTERM ignored for the rest of the process (a node already stopping)."""
    for sig in STOP_SIGNALS:
        signal.signal(sig, signal.SIG_IGN)


def remap_rules(args) -> list[str]:
    """Return the `-r`/`--remap` rules of the ROS arguments in a command line ('[node:]from:=to')."""
    return start_checks.ros_option_values(args, ("-r", "--remap"))


def namespaced_clock(args) -> list[str]:
    """
    Return the command line, with `-r /clock:=<ns>/clock` added for a node started in a namespace.

    Added when the node is started in a namespace (`-r __ns:=`) whose /clock is not remapped already: loops started by
    hand in /r1 and /r2 then keep their sim times apart, as `reactor-sim run` does; a loop in the root namespace serves
    /clock to every use_sim_time node.
    """
    args = list(args or [])
    rules = [rule.split(":=", 1) for rule in remap_rules(args) if ":=" in rule]
    namespaces = [to for source, to in rules if source.rsplit(":", 1)[-1] == "__ns"]
    if not namespaces or namespaces[-1].strip("/") == "" or any(
            source.rsplit(":", 1)[-1] in ("/clock", "clock") for source, _ in rules):
        return args
    return [*args, "--ros-args", "-r", f"/clock:=/{namespaces[-1].strip('/')}/clock"]


def deliver_pending(node) -> None:
    """
    Before a stopping node's writers go.

    Let their matched reliable readers acknowledge what was published, DELIVER_S at most in all. A reader that lags (a
    recorder on a loaded machine, started by hand, issue 20 item 8) would lose every sample still queued in a writer
    destroyed under it.
    """
    from rclpy.duration import Duration

    deadline = time.monotonic() + DELIVER_S
    for publisher in list(node.publishers):
        left = deadline - time.monotonic()
        if left <= 0:
            return
        try:
            publisher.wait_for_all_acked(Duration(seconds=left))
        except (RCLError, RuntimeError):
            continue


def run_node(node_class, args=None) -> int:
    """
    Run a node as every node's main(): init, spin until shutdown, return the exit code.

    The executor is rclpy's EventsExecutor (C++ event queue, one thread like SingleThreadedExecutor):
    on this graph it needs about a third of the CPU time per sample of SingleThreadedExecutor, whose
    Python wait-set rebuild on every wake-up dominates a node's cost (bench/bench_graph.py).

    A node ends the spin by setting ``node.exit_code``. SIGINT and SIGTERM, once or several times in a row
    (Ctrl-C pressed twice, `ros2 launch` forwarding a SIGINT the node already got), only set a stop flag
    that the spin loop reads every STOP_POLL_S; once the loop ends both are ignored (SIG_IGN, which the
    interpreter keeps through its finalization, where it would restore the default, fatal action): no
    KeyboardInterrupt is ever raised, so none can hit rclpy's teardown (a second one there aborts the
    process), and the node exits 0. A NodeStartError (bad
    start parameter) prints one line and returns 2; so do a broken params file, a start value of the
    wrong type or out of range (refused from the interface table before it is declared:
    reactor_sim.ros.parameters.declare) and a params-file key the node does not have (reactor_sim.ros.start_checks: the
    line names the file, the
    key and the expectation).
    """
    arguments = sys.argv if args is None else args
    stop = []
    for sig in STOP_SIGNALS:
        signal.signal(sig, lambda number, frame: stop.append(number))
    broken = start_checks.params_file_error(arguments)
    if broken:
        print(f"{node_class.NODE_NAME}: error: {broken}", file=sys.stderr)
        return EXIT_USER_ERROR
    try:
        localhost_by_default()
        rclpy.init(args=namespaced_clock(arguments), signal_handler_options=SignalHandlerOptions.NO)
    except RCLError as error:
        print(f"{node_class.NODE_NAME}: error: {start_checks.init_error(error, arguments)}", file=sys.stderr)
        return EXIT_USER_ERROR
    executor = EventsExecutor()
    node = None
    try:
        try:
            node = node_class()
        except ParameterException as error:
            raise NodeStartError(str(error)) from None
        unknown = start_checks.unknown_parameter_error(node, arguments)
        if unknown:
            raise NodeStartError(unknown)
        executor.add_node(node)
        while not stop and rclpy.ok() and node.exit_code is None:
            executor.spin_once(timeout_sec=STOP_POLL_S)
    except NodeStartError as error:
        line = start_checks.start_error(str(error), error.parameter, arguments, node_class.NODE_NAME)
        print(f"{node_class.NODE_NAME}: error: {line}", file=sys.stderr)
        return EXIT_USER_ERROR
    except ExternalShutdownException:
        pass
    finally:
        ignore_stop_signals()
        if node is not None:
            deliver_pending(node)
        executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0 if node is None or node.exit_code is None else node.exit_code
