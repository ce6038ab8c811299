"""Standard ROS 2 launch file for a real Jazzy install: the same graph as config/graph.yaml.

    ros2 launch btc_bringup btc_graph.launch.py [graph:=my_graph.yaml] [namespace:=uav2] [one_process:=true]

The graph YAML is the single description; this file only translates it into launch_ros Node actions (params
files, overrides, remaps, the graph's namespace). launch_ros keys the overrides by the node's fully qualified name,
so they apply inside the namespace (a bare `node_name:` key of a params file would only match a node in the root
namespace). Where ros2 launch is not installable, `launch_graph` (btc_bringup.launcher) starts the same
executables.
"""

import yaml
from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def _share_path(spec):
    if ":" in spec and not spec.startswith("/"):
        pkg, rel = spec.split(":", 1)
        return f"{get_package_share_directory(pkg)}/{rel}"
    return spec


def _nodes(context):
    path = LaunchConfiguration("graph").perform(context)
    doc = yaml.safe_load(open(path).read())
    use_sim_time = bool(doc.get("use_sim_time", False))
    namespace = LaunchConfiguration("namespace").perform(context) or str(doc.get("namespace", "btc"))
    namespace = "/" + namespace.strip("/")
    one_process = {"": bool(doc.get("one_process", False)), "true": True, "false": False}[
        LaunchConfiguration("one_process").perform(context).lower()]
    actions = []
    contained = [n["name"] for n in doc["nodes"] if one_process and n.get("plugin")]
    if contained:  # graph_container reads the same graph YAML and gives each node its own ros arguments
        nice = min(int(n.get("nice", 0)) for n in doc["nodes"] if n["name"] in contained)
        actions.append(Node(package="btc_bringup", executable="graph_container",
                            arguments=[path, "--namespace", namespace, "--nodes", ",".join(contained)],
                            prefix=f"nice -n {nice}" if nice else None, output="screen", emulate_tty=True))
    for n in doc["nodes"]:
        if n["name"] in contained:
            continue
        params = [_share_path(f) for f in n.get("params_files", [])]
        overrides = dict(n.get("parameters") or {})
        if use_sim_time and n["name"] != "sim_node":
            overrides.setdefault("use_sim_time", True)
        if overrides:
            params.append(overrides)
        nice = int(n.get("nice", 0))  # the same scheduling priority as launch_graph gives the node
        actions.append(Node(package=n["package"], executable=n["executable"], name=n["name"], namespace=namespace,
                            parameters=params, remappings=list((n.get("remaps") or {}).items()),
                            prefix=f"nice -n {nice}" if nice else None, output="screen", emulate_tty=True))
    return actions


def generate_launch_description():
    default_graph = f"{get_package_share_directory('btc_bringup')}/config/graph.yaml"
    return LaunchDescription([
        DeclareLaunchArgument("graph", default_value=default_graph, description="graph YAML"),
        DeclareLaunchArgument("namespace", default_value="",
                              description="namespace of every node (default: the graph YAML's, btc)"),
        DeclareLaunchArgument("one_process", default_value="",
                              description="true: the nodes with a plugin in one graph_container process "
                                          "(default: the graph YAML's one_process)"),
        OpaqueFunction(function=_nodes),
    ])
