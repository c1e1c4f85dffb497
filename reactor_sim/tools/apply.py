"""
Set tuned gains on a running controller node through rcl_interfaces parameter services.

All parameters go in one SetParametersAtomically request (the atomic form of SetParameters, served by
every rclpy node): the node validates the change as a whole and applies all of it, bumpless through
Controller.configure, or none of it; a rejection comes back with the node's reason.
"""
from __future__ import annotations

from reactor_sim.errors import UserError

SERVICE_TIMEOUT_S = 10.0


def check_node_name(node_name: str) -> None:
    if not node_name.startswith("/") or len(node_name.strip("/")) == 0:
        raise UserError(f"--apply needs a fully qualified node name such as /ns/controller, got {node_name!r}")


def apply_gains(node_name: str, controller_type: str, gains: dict, timeout: float = SERVICE_TIMEOUT_S) -> str:
    """Send controller_type and the gains to ``node_name``; 'ok' or raise UserError with the node's reasons."""
    import rclpy
    import rclpy.executors
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParametersAtomically

    check_node_name(node_name)
    service = node_name.rstrip("/") + "/set_parameters_atomically"
    from reactor_control.laws.controllers import Gains

    names = ["controller_type"] + [name for name in Gains.field_names() if name in gains]
    request = SetParametersAtomically.Request()
    for name in names:
        if name == "controller_type":
            value = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=controller_type)
        else:
            value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=float(gains[name]))
        request.parameters.append(Parameter(name=name, value=value))
    from reactor_sim.ros.discovery import localhost_by_default

    localhost_by_default()
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node("reactor_sim_tune_apply", context=context)
        client = node.create_client(SetParametersAtomically, service)
        if not client.wait_for_service(timeout_sec=timeout):
            raise UserError(f"no service {service} within {timeout:g} s (is the controller node running? "
                            "check the name, ROS_DOMAIN_ID and the namespace)")
        future = client.call_async(request)
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(node)
        executor.spin_until_future_complete(future, timeout_sec=timeout)
        if not future.done() or future.result() is None:
            raise UserError(f"{service} did not answer within {timeout:g} s")
        result = future.result().result
        if not result.successful:
            raise UserError(f"{node_name} rejected the gains, none applied: {result.reason}")
        return "ok"
    finally:
        context.try_shutdown()
