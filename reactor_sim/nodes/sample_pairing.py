"""
Pairing of temperature and setpoint samples for the nodes that answer `temperature` with `control_input`.

Lockstep (docs/architecture.md, step 3): sample t_k is computed once both temperature and setpoint stamped
t_k are here, exactly once; a repeated temperature sample is answered with the stored u_k. Real time: each
temperature sample is answered with the latest setpoint; one that came before any setpoint is answered when the
first setpoint comes (sample 0 went unanswered whenever its setpoint came second: exit 5 beside two CPU burners).
A non-finite temperature or setpoint is counted on `diagnostics` (rejected_temperature_nonfinite,
rejected_setpoint_nonfinite) and warned about, and never reaches the control law: the last valid setpoint is
held, and a non-finite temperature is answered with the last u (or not at all before the first u). A temperature
stamped before the last one answered means sim time went back (the plant was reset): the node restarts
(``restart``), as at its first sample.
"""
from __future__ import annotations

import math
from abc import ABC, abstractmethod

from sensor_msgs.msg import Temperature

from reactor_sim.ros.diagnostics import WARN_THROTTLE_S
from reactor_sim.ros.stamps import in_lookahead_window, stamp_ns


class SamplePairing(ABC):
    """
    Mixin for an rclpy Node with a `diagnostics` (reactor_sim.ros.diagnostics.Diagnostics).

    The node calls init_pairing, subscribes on_temperature and on_setpoint, and supplies compute_u (the
    control law for one paired sample) and publish (send the stored u stamped with a sample's stamp);
    ready_to_answer may hold answers back (the sample stays pending until the next callback).
    """

    def init_pairing(self, lockstep: bool, h: float) -> None:
        self.lockstep = lockstep
        self.pairing_h = h
        self.y = None
        self.y_stamp = -1
        self.ys = None
        self.setpoints: dict[int, float] = {}
        self.answered_stamp = -1
        self.u = None

    @abstractmethod
    def compute_u(self, ys: float, y: float) -> float:
        """Return u for the held sample (stamp self.y_stamp) from setpoint ys and temperature y."""

    @abstractmethod
    def publish(self, stamp: int) -> None:
        """Publish self.u stamped `stamp`."""

    def ready_to_answer(self) -> bool:
        return True

    def restart(self) -> None:
        """Start afresh at the next sample (the node resets its control law too)."""
        self.init_pairing(self.lockstep, self.pairing_h)

    def on_setpoint(self, msg: Temperature) -> None:
        ys = msg.temperature
        if not math.isfinite(ys):
            self.diagnostics.count("rejected_setpoint_nonfinite")
            self.get_logger().warn(f"setpoint {ys} is not finite: holding ys = {self.ys}",
                                   throttle_duration_sec=WARN_THROTTLE_S)
            if self.ys is None:
                return
            ys = self.ys
        self.ys = ys
        if self.lockstep:
            stamp = stamp_ns(msg.header.stamp)
            if stamp > self.answered_stamp and in_lookahead_window(stamp, max(self.y_stamp, self.answered_stamp),
                                                                   self.pairing_h):
                self.setpoints[stamp] = ys
            elif stamp > self.answered_stamp:
                self.diagnostics.count("ignored_setpoint_stamp")
            if stamp == self.y_stamp:
                self.answer()
        else:
            self.answer()       # a temperature that came before any setpoint (sample 0 on a loaded machine)

    def on_temperature(self, msg: Temperature) -> None:
        stamp = stamp_ns(msg.header.stamp)
        if stamp < max(self.answered_stamp, self.y_stamp):
            self.restart()
        if self.lockstep and stamp == self.answered_stamp:
            self.publish(stamp)
            return
        y = msg.temperature
        self.y_stamp = stamp
        if not math.isfinite(y):
            self.diagnostics.count("rejected_temperature_nonfinite")
            self.get_logger().warn(f"temperature {y} is not finite: holding u = {self.u}",
                                   throttle_duration_sec=WARN_THROTTLE_S)
            if self.u is not None:
                self.answered_stamp = stamp
                self.publish(stamp)
            return
        self.y = y
        self.answer()

    def answer(self) -> None:
        """Compute u for the held sample (lockstep: with the setpoint of its stamp) and publish it."""
        if self.y is None or self.y_stamp == self.answered_stamp or not self.ready_to_answer():
            return
        if self.lockstep:
            ys = self.setpoints.get(self.y_stamp)
            if ys is None:
                return
            for stamp in [s for s in self.setpoints if s <= self.y_stamp]:
                del self.setpoints[stamp]
        elif self.ys is None:
            self.get_logger().warn("no setpoint received yet: temperature not answered",
                                   throttle_duration_sec=WARN_THROTTLE_S)
            return
        else:
            ys = self.ys
        self.u = float(self.compute_u(ys, self.y))
        self.answered_stamp = self.y_stamp
        self.publish(self.y_stamp)
