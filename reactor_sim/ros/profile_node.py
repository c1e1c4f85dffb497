"""ProfileNode: the base of the setpoint and disturbance nodes (a core profile as ROS parameters)."""
from __future__ import annotations

import math
import time
from dataclasses import fields as dataclass_fields

from rosgraph_msgs.msg import Clock

from reactor_control.loop import interface
from reactor_sim.plant.profiles import MAX_PAIRS, PAIR_FIELDS, ProfileError, profile_from_spec
from reactor_sim.sample_grid import sample_of_stamp
from reactor_sim.ros.diagnostics import Diagnostics
from reactor_sim.ros.node_runtime import NodeStartError
from reactor_sim.ros.parameters import ACCEPTED, RCLPY_PARAMETERS, TableNode, declare, rejected
from reactor_sim.ros.qos import CLOCK_QOS, SAMPLE_QOS
from reactor_sim.ros.sim_time import feed_sim_time, use_sim_time_by_default, wall_timer
from reactor_sim.ros.stamps import sample_stamp_ns, sample_time, set_stamp, stamp_ns


class ProfileNode(TableNode):
    """
    Base of the setpoint and disturbance nodes: a reactor_sim.plant.profiles profile as ROS parameters.

    Parameters (reactor_control.loop.interface.NODES[NODE_NAME]): ``profile`` (its name) and every field of every
    profile in ``KINDS``, each with a value
    (``FIELDS``, reactor_control.loop.node_defaults: the thesis experiment's, else the profile's default; a
    schedule's ``steps``, a table's ``points`` flattened to [t0, v0, t1, v1, ...]). The profile is built with
    profile_from_spec from ``profile`` and the values of its fields, so a value it rejects is rejected here with the
    same reason. A field may be set whatever the current profile: one the profile does not use is kept for a
    later switch, so a new profile is set up field by field first and switched to last, and what is
    published is always what the parameters show. Lockstep: on each /clock tick t_k the values up to
    t_(k+lookahead), each stamped with its sample time (docs/architecture.md, lockstep protocol step 2);
    /clock going back (the plant reset) starts the stream afresh. Real time: on each /clock tick the value at
    its time, stamped with it (so every sample the plant publishes has its setpoint; a timer of its own lost
    samples to its phase under load, sample 0 among them); every h wall seconds while no tick comes.
    Published with SAMPLE_QOS (volatile): a late joiner receives the next sample, not a backlog.
    """

    NODE_NAME = ""
    KINDS: dict = {}
    FIELDS: dict = {}
    TOPIC = ""

    def __init__(self):
        super().__init__(self.NODE_NAME)
        self.exit_code = None
        self.users = {name: sorted(k for k, cls in self.KINDS.items()
                                   if name in {f.name for f in dataclass_fields(cls)})
                      for name in self.FIELDS}
        declare(self, interface.NODES[self.NODE_NAME])
        use_sim_time_by_default(self, clock_in_hand=True)
        self.h = self.get_parameter("h").value
        self.lookahead = self.get_parameter("lookahead").value
        self.sent: dict[int, float] = {}
        self.clock_k = -1
        self.lockstep = self.get_parameter("lockstep").value
        try:
            self.profile = self.build(self.profile_values())
        except ProfileError as error:
            raise NodeStartError(str(error)) from None
        self.clock_ns = None
        self.clock_wall = 0.0
        self.published_ns = None
        self.started = time.monotonic_ns()
        self.msg = self.make_message()
        self.diagnostics = Diagnostics(self)
        self.publisher = self.diagnostics.create_publisher(type(self.msg), self.TOPIC, SAMPLE_QOS)
        self.create_subscription(Clock, "/clock", self.take_clock, CLOCK_QOS)
        if not self.lockstep:
            wall_timer(self, self.h, self.on_timer)
        self.add_on_set_parameters_callback(self.on_set_parameters)

    def make_message(self):
        raise NotImplementedError

    def set_value(self, value: float) -> None:
        raise NotImplementedError

    def profile_values(self) -> dict:
        """Return profile and every field parameter."""
        return {name: self.get_parameter(name).value for name in ("profile", *self.FIELDS)}

    def build(self, values: dict, name: str | None = None):
        """Return the profile ``name`` (default: values["profile"]) with its fields from ``values``."""
        name = values["profile"] if name is None else name
        spec = {"profile": name}
        cls = self.KINDS.get(name)
        for f in dataclass_fields(cls) if cls else ():
            value = values[f.name]
            if f.name in PAIR_FIELDS and len(value) > 2 * MAX_PAIRS:
                raise ProfileError(f"{self.TOPIC}.{f.name}: expected at most {MAX_PAIRS} [time, value] pairs, got "
                                   f"{len(value) // 2}")
            if not all(math.isfinite(v) for v in (value if f.name in PAIR_FIELDS else [value])):
                raise ProfileError(f"{self.TOPIC}.{f.name}: expected finite numbers, got {value!r}")
            if f.name in PAIR_FIELDS:
                if len(value) % 2:
                    raise ProfileError(f"{self.TOPIC}.{f.name}: expected pairs [t0, v0, t1, v1, ...], got "
                                       f"{list(value)}")
                value = [[value[i], value[i + 1]] for i in range(0, len(value), 2)]
            spec[f.name] = value
        return profile_from_spec(spec, self.KINDS, self.TOPIC)

    def on_set_parameters(self, parameters):
        """
        Check a change against every profile that uses a changed field, and apply it to the current profile.

        A field set before the switch to its profile is thus already valid there; the change applies at once.
        """
        changes = {p.name: p.value for p in parameters}
        for name in changes:
            if name != "profile" and name not in self.FIELDS and name not in RCLPY_PARAMETERS:
                return rejected(name, changes[name], "cannot be changed while the node runs")
        values = self.profile_values()
        values.update(changes)
        try:
            for name in changes:
                for kind in self.users.get(name, ()):
                    self.build(values, kind)
            profile = self.build(values)
        except ProfileError as error:
            name = next(iter(changes))
            return rejected(name, changes[name], str(error))
        self.profile = profile
        return ACCEPTED

    def take_clock(self, msg) -> None:
        """Take a /clock tick to the node's clock (its time source does not read /clock itself), then on_clock."""
        feed_sim_time(self, msg)
        self.on_clock(msg)

    def on_clock(self, msg) -> None:
        """
        Lockstep: on /clock t_k publish the samples up to t_{k+lookahead} not yet sent.

        When t_k repeats (the plant re-publishes a sample whose inputs were lost) send the same values again.
        """
        self.clock_ns = stamp_ns(msg.clock)
        if not self.lockstep:
            self.clock_wall = time.monotonic()
            if self.clock_ns != self.published_ns:
                self.publish(self.clock_ns)
            return
        k = sample_of_stamp(self.clock_ns, self.h)
        if k is None:
            self.publish(self.clock_ns)
            return
        if k < self.clock_k:            # sim time went back: the plant was reset
            self.sent.clear()
        repeated = k == self.clock_k
        self.clock_k = k
        for j in range(k, k + self.lookahead + 1):
            if j not in self.sent:
                self.sent[j] = self.publish(sample_stamp_ns(j, self.h))
            elif repeated:
                self.publish(sample_stamp_ns(j, self.h), self.sent[j])
        if len(self.sent) > self.lookahead + 1:  # only this tick's window is kept (a foreign tick's is dropped)
            for j in [j for j in self.sent if not k <= j <= k + self.lookahead]:
                del self.sent[j]

    def on_timer(self) -> None:
        """
        Real time without /clock for 2 h (none yet, a paused plant, a real plant that sends none).

        The value at the newest /clock time, or at the wall time since start.
        """
        if self.clock_ns is None:
            self.publish(time.monotonic_ns() - self.started)
        elif time.monotonic() - self.clock_wall > 2 * self.h:
            self.publish(self.clock_ns)

    def publish(self, ns: int, value: float | None = None) -> float:
        """Publish the profile's value at the sim time of stamp ns (or the given value), stamped ns; return it."""
        if value is None:
            value = float(self.profile(sample_time(ns, self.h)))
        self.set_value(value)
        set_stamp(self.msg.header.stamp, ns)
        self.publisher.publish(self.msg)
        self.published_ns = ns
        return value
