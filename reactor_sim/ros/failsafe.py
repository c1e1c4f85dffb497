"""
The real-time fail-safe of a node in the plant's place (the plant node, the tclab node).

A controller silent for ``controller_timeout`` wall seconds is replaced by ``failsafe_u`` (WARN on diagnostics,
counted as ``failsafe_engaged``) until a control_input comes again (OK, 'control_input is back'). Only a
control_input the node takes is a sign of life: a refused one (NaN, misnamed) keeps the fail-safe.
"""
from __future__ import annotations

import time

from reactor_sim.ros.diagnostics import Diagnostics


class RealTimeFailSafe:
    """
    The fail-safe u of a real-time loop whose controller went silent.

    ``settings`` is the node's live settings (``controller_timeout``, ``failsafe_u``), read at every tick.
    """

    def __init__(self, node, diagnostics: Diagnostics, settings: dict):
        self.node = node
        self.diagnostics = diagnostics
        self.settings = settings
        self.reset()

    def reset(self) -> None:
        """Not engaged; the silence counts from now."""
        self.engaged = False
        self.start()

    def start(self) -> None:
        """Count the controller's silence from now (the loop starts or resumes)."""
        self.heard_at = time.monotonic()

    def heard(self) -> None:
        """Take a control_input as the controller's sign of life: an engaged fail-safe ends."""
        self.heard_at = time.monotonic()
        if self.engaged:
            self.engaged = False
            self.node.get_logger().info("control_input is back: fail-safe ended")
            self.diagnostics.report(Diagnostics.OK, "control_input is back")

    def u(self, latest: float | None) -> float:
        """
        Return the u of this tick.

        The latest control_input, or failsafe_u while the controller is silent (or has not spoken yet).
        """
        timeout = self.settings["controller_timeout"]
        if time.monotonic() - self.heard_at > timeout and not self.engaged:
            self.engaged = True
            reason = f"no control_input for {timeout} s: fail-safe u = {self.settings['failsafe_u']}"
            self.node.get_logger().warn(reason)
            self.diagnostics.count("failsafe_engaged")
            self.diagnostics.report(Diagnostics.WARN, reason)
        return self.settings["failsafe_u"] if self.engaged or latest is None else latest
