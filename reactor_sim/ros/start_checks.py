"""
A node's start-up errors as one line naming the file, the key and what was expected (issue 5).

rclpy reports a broken params file (missing, not YAML) as an RCLError from rclpy.init and silently ignores a
key no parameter is declared for; a value of the wrong type or out of range is refused from the interface
table before it is declared (reactor_sim.ros.parameters.declare). node_runtime.run_node turns each into one
line (exit 2) with these helpers, so that `controller --ros-args --params-file tuned.yaml` with a typo says
where and what.
"""
from __future__ import annotations

import re
from pathlib import Path

import yaml

from reactor_sim.ros.rclpy_adapter import declared_parameter_names


class ParamsFileLoader(yaml.SafeLoader):
    """
    YAML as rcl's params-file parser reads it.

    Safe, and a `!!python/tuple` sequence (what launch_ros's Node writes for a list parameter given in a dict, e.g.
    initial_state) is a list.
    """


ParamsFileLoader.add_constructor("tag:yaml.org,2002:python/tuple", lambda loader, node: loader.construct_sequence(node))


def read_params_file(path: str):
    return yaml.load(Path(path).read_text(), Loader=ParamsFileLoader)


def params_files(args) -> list[str]:
    """Return the files given with --params-file in a node's command line."""
    args = list(args or [])
    return [args[i + 1] for i, arg in enumerate(args[:-1]) if arg == "--params-file"]


def _yaml_error(path: str) -> str | None:
    try:
        read_params_file(path)
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
        return f"{path}: not valid YAML: {getattr(error, 'problem', None) or error}{where}"
    return None


def params_file_error(args) -> str | None:
    """
    Return the error of a params file that is missing or not valid YAML, checked before rclpy.init.

    rclpy.init would also log rcl's own multi-line error.
    """
    for path in params_files(args):
        if not Path(path).is_file():
            return f"{path}: params file not found"
        error = _yaml_error(path)
        if error:
            return error
    return None


def init_error(error: Exception, args) -> str:
    """One line for an rclpy.init failure: which params file is missing or broken, and how."""
    text = str(error)
    for path in params_files(args):
        if path not in text:
            continue
        if not Path(path).is_file():
            return f"{path}: params file not found"
        return _yaml_error(path) or (f"{path}: not a ROS params file (expected {{<node>: {{ros__parameters: "
                                     f"{{name: value}}}}}}): {text.splitlines()[0]}")
    return text.splitlines()[0] if text else type(error).__name__


def _flatten(values: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in values.items():
        if isinstance(value, dict):
            out.update(_flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def file_parameters(args, node_name: str, fully_qualified: str | None = None) -> dict[str, tuple[str, object]]:
    """
    Return name -> (params file, value) of every parameter the params files give this node.

    Sections /**, the node's name or its fully qualified name.
    """
    names = {"/**", "**", node_name, f"/{node_name}", f"/**/{node_name}"}
    if fully_qualified:
        names |= {fully_qualified, fully_qualified.lstrip("/")}
    found = {}
    for path in params_files(args):
        try:
            data = read_params_file(path) or {}
        except (OSError, yaml.YAMLError):
            continue
        if not isinstance(data, dict):
            continue
        for section, body in data.items():
            if section in names and isinstance(body, dict) and isinstance(body.get("ros__parameters"), dict):
                for name, value in _flatten(body["ros__parameters"]).items():
                    found[name] = (path, value)
    return found


def ros_option_values(args, options: tuple[str, ...]) -> list[str]:
    """
    Return the values of the ROS arguments ``options`` (e.g. ("-p", "--param")) in a command line.

    What follows each of them between `--ros-args` and `--` (or the end).
    """
    args = list(args or [])
    values, ros = [], False
    for i, arg in enumerate(args):
        if arg == "--ros-args":
            ros = True
        elif arg == "--":
            ros = False
        elif ros and arg in options and i + 1 < len(args):
            values.append(args[i + 1])
    return values


def command_line_parameters(args, node_name: str) -> list[str]:
    """Names given this node with `-p name:=value` / `--param` (also `<node>:name:=value`)."""
    names = []
    for value in ros_option_values(args, ("-p", "--param")):
        target, _, name = value.split(":=", 1)[0].rpartition(":")
        if ":=" in value and target in ("", node_name):
            names.append(name)
    return names


def unknown_parameter_error(node, args) -> str | None:
    """
    Return the first params-file key or `-p` name the node has no parameter for, as one line (None: all known).

    rclpy would ignore it silently.
    """
    declared = declared_parameter_names(node)
    for name, (path, _) in file_parameters(args, node.get_name(), node.get_fully_qualified_name()).items():
        if not node.has_parameter(name):
            return f"{path}: {name}: unknown parameter of node {node.get_name()}; expected one of {declared}"
    for name in command_line_parameters(args, node.get_name()):
        if not node.has_parameter(name):
            return f"-p {name}: unknown parameter of node {node.get_name()}; expected one of {declared}"
    return None


def _source(name: str, args, node_name: str) -> str:
    path = file_parameters(args, node_name).get(name, (None,))[0]
    return f"{path}: " if path else ""


def start_error(message: str, parameter: str | None, args, node_name: str) -> str:
    """
    Return a start error prefixed by the params file that set the parameter.

    The parameter is named, else the message's leading name, as in a node's own '<name>=<value>: why'.
    """
    name = parameter or re.split(r"[=: ]", message, maxsplit=1)[0]
    return _source(name, args, node_name) + message
