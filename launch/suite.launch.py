"""The suite's five nodes, as ROS 2 launches them.

    ros2 launch tube_modal_ros suite.launch.py [namespace:=tube] [params_file:=FILE]
                                               [record:=true] [bag:=PATH] [zloop:=true]
                                               [instrument:=nidaqmx]
                                               [instrument_address:=HOST:PORT]

``params_file`` defaults to the installed ``config/pt130.yaml`` (the realistic bench); with
``record:=true`` a ``bag_recorder`` records the sweep topics into ``bag`` (default: a
``bags/session_<time>`` folder in the working directory); with ``zloop:=true`` the
``z_controller`` runs too, its bench from the same file. With ``instrument:=nidaqmx`` the
``amplifier`` and the ``sensor`` drive an NI-DAQmx device (``instrument_address``: NI's gRPC
Device Server, empty for the local driver) and ``plant_sim`` does not run: the tube is real.
Ctrl-C stops every node. Each node runs in its SROS2 enclave, ``/tube_modal_ros/<node>``
(``--ros-args --enclave``): with ``ROS_SECURITY_KEYSTORE`` from ``tube-modal security init``,
``ROS_SECURITY_ENABLE=true`` and ``ROS_SECURITY_STRATEGY=Enforce`` the suite is secured;
without them the enclave is only the node's name in the graph (docs/security.md).
"""

from __future__ import annotations

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node

from launch import LaunchDescription

NODES = ("amplifier", "plant_sim", "sensor", "frf_identifier", "gain_optimizer")


def enclave(name: str) -> list[str]:
    """The node's SROS2 enclave, as ROS arguments."""
    return ["--enclave", f"/tube_modal_ros/{name}"]


def generate_launch_description() -> LaunchDescription:
    share = get_package_share_directory("tube_modal_ros")
    namespace = LaunchConfiguration("namespace")
    params = LaunchConfiguration("params_file")
    record = LaunchConfiguration("record")
    bag = LaunchConfiguration("bag")
    zloop = LaunchConfiguration("zloop")
    actions = [
        DeclareLaunchArgument("namespace", default_value="tube", description="node namespace"),
        DeclareLaunchArgument(
            "params_file",
            default_value=os.path.join(share, "config", "pt130.yaml"),
            description="ROS 2 parameter file for every node",
        ),
        DeclareLaunchArgument(
            "record", default_value="false", description="also record the sweep topics"
        ),
        DeclareLaunchArgument("bag", default_value="", description="bag path ('' for a new one)"),
        DeclareLaunchArgument(
            "zloop", default_value="false", description="also run the z_controller"
        ),
        DeclareLaunchArgument(
            "instrument",
            default_value="simulated",
            description="simulated (plant_sim is the tube) or nidaqmx (a real device)",
        ),
        DeclareLaunchArgument(
            "instrument_address",
            default_value="",
            description="host:port of NI's gRPC Device Server ('' for the local driver)",
        ),
    ]
    instrument = LaunchConfiguration("instrument")
    address = LaunchConfiguration("instrument_address")
    simulated = ["'", instrument, "' == 'simulated'"]
    # On an instrument: its kind, and its address where one is given (an empty string
    # parameter is not one every ROS 2 release reads back).
    variants = (
        (simulated, []),
        (
            ["'", instrument, "' != 'simulated' and '", address, "' == ''"],
            [{"instrument.kind": instrument}],
        ),
        (
            ["'", instrument, "' != 'simulated' and '", address, "' != ''"],
            [{"instrument.kind": instrument, "instrument.address": address}],
        ),
    )
    for name in NODES:
        if name not in ("amplifier", "sensor"):
            actions.append(
                Node(
                    package="tube_modal_ros",
                    executable=name,
                    name=name,
                    namespace=namespace,
                    parameters=[params],
                    output="screen",
                    ros_arguments=enclave(name),
                    condition=IfCondition(PythonExpression(simulated))
                    if name == "plant_sim"
                    else None,
                )
            )
            continue
        for test, extra in variants:
            actions.append(
                Node(
                    package="tube_modal_ros",
                    executable=name,
                    name=name,
                    namespace=namespace,
                    parameters=[params, *extra],
                    output="screen",
                    ros_arguments=enclave(name),
                    condition=IfCondition(PythonExpression(test)),
                )
            )
    for given in (True, False):  # a bag path given, or the recorder's own session folder
        test = "!=" if given else "=="
        actions.append(
            Node(
                package="tube_modal_ros",
                executable="bag_recorder",
                name="bag_recorder",
                namespace=namespace,
                parameters=[params, {"bag.path": bag}] if given else [params],
                output="screen",
                ros_arguments=enclave("bag_recorder"),
                condition=IfCondition(
                    PythonExpression(
                        ["'", record, "'.lower() == 'true' and '", bag, f"' {test} ''"]
                    )
                ),
            )
        )
    actions.append(
        Node(
            package="tube_modal_ros",
            executable="z_controller",
            name="z_controller",
            namespace=namespace,
            parameters=[params, {"bench.params_file": params}],
            output="screen",
            ros_arguments=enclave("z_controller"),
            condition=IfCondition(zloop),
        )
    )
    return LaunchDescription(actions)
