"""
ROS launch of one experiment file, for users who have ROS launch.

The runner `reactor-sim run` stays the tool when it is absent, and the one that collects the metrics and records bags:

    ros2 launch reactor_sim experiment.launch.py                                   # the thesis PID setpoint test
    share=$(ros2 pkg prefix --share reactor_sim)
    ros2 launch reactor_sim experiment.launch.py experiment:=$share/config/tdof_npid_disturbance.yaml
    ros2 launch reactor_sim experiment.launch.py experiment:=my.yaml mode:=realtime namespace:=r1

Starts plant, controller, setpoint and disturbance with the experiment's parameters (the ones `reactor-sim run`
gives them; a cascade or nmpc experiment starts that node in the controller's place) in the experiment's
namespace (graph.namespace, else its name; `namespace:=/` for the root, where the plant serves /clock to every
use_sim_time node). The nodes need no start order: a lockstep plant waits for its controller. Ctrl-C stops
every node (exit 0). Each node is started through the runner's launcher (reactor_sim.tools.child_process), so
it also stops (exit 0) when launch itself dies: launch leaves its processes running on SIGTERM. A
`--launch-prefix` (e.g. gdb) still applies, after the launcher.
"""
import shlex
from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from reactor_control.loop.experiment import load_experiment
from reactor_sim.tools.child_process import launcher
from reactor_sim.tools.node_arguments import node_parameters


def experiment_nodes(context):
    experiment = load_experiment(LaunchConfiguration("experiment").perform(context))
    mode = LaunchConfiguration("mode").perform(context) or experiment.mode
    namespace = LaunchConfiguration("namespace").perform(context) or experiment.namespace or experiment.name
    parameters = node_parameters(experiment, mode)
    parameters["plant"]["running"] = True
    prefix = [shlex.join(launcher([])), " ", LaunchConfiguration("launch-prefix", default="")]
    return [Node(package="reactor_sim", executable=name, name=name, exec_name=name,
                 namespace=namespace.strip("/") or None, parameters=[values], output="screen", prefix=prefix)
            for name, values in parameters.items()]


def generate_launch_description():
    default = str(Path(get_package_share_directory("reactor_sim")) / "config" / "pid_setpoint.yaml")
    return LaunchDescription([
        DeclareLaunchArgument("experiment", default_value=default, description="experiment YAML file"),
        DeclareLaunchArgument("mode", default_value="", description="lockstep | realtime (default: graph.mode)"),
        DeclareLaunchArgument("namespace", default_value="", description="ROS namespace (default: graph.namespace, "
                                                                         "else the experiment's name; / for none)"),
        OpaqueFunction(function=experiment_nodes),
    ])
