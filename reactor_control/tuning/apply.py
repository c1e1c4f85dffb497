"""Set tuned gains on a running controller node through its rcl_interfaces/srv/SetParameters service.

All parameters go in one request; the node handles the request in one callback of its executor, so no
sample is computed between the individual changes, and each change is bumpless (Controller.configure).
"""
from __future__ import annotations

from reactor_sim.cli import UserError

SERVICE_TIMEOUT_S = 10.0


def apply_gains(node_name: str, controller_type: str, gains: dict, timeout: float = SERVICE_TIMEOUT_S) -> str:
    """Send controller_type and the gains to ``node_name``; 'ok' or raise UserError with the node's reasons."""
    import rclpy
    import rclpy.executors
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    if not node_name.startswith("/"):
        raise UserError(f"--apply needs a fully qualified node name such as /ns/controller, got {node_name!r}")
    service = node_name.rstrip("/") + "/set_parameters"
    names = ["controller_type", "kp", "ki", "kd", "alpha", "beta", "n", "sigma"]
    request = SetParameters.Request()
    for name in names:
        if name == "controller_type":
            value = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=controller_type)
        else:
            value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=float(gains[name]))
        request.parameters.append(Parameter(name=name, value=value))
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node("reactor_sim_tune_apply", context=context)
        client = node.create_client(SetParameters, service)
        if not client.wait_for_service(timeout_sec=timeout):
            raise UserError(f"no service {service} within {timeout:g} s (is the controller node running? "
                            "check the name, ROS_DOMAIN_ID and the namespace)")
        future = client.call_async(request)
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(node)
        executor.spin_until_future_complete(future, timeout_sec=timeout)
        if not future.done() or future.result() is None:
            raise UserError(f"{service} did not answer within {timeout:g} s")
        failures = [f"{name}: {result.reason}" for name, result in zip(names, future.result().results)
                    if not result.successful]
        if failures:
            raise UserError(f"{node_name} rejected " + "; ".join(failures))
        return "ok"
    finally:
        context.try_shutdown()
