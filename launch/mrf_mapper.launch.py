"""Start the mrf_mapper node with the installed params file (or yours).

    ros2 launch mrf_occupancy_ros mrf_mapper.launch.py
    ros2 launch mrf_occupancy_ros mrf_mapper.launch.py namespace:=robot1 use_sim_time:=true \
        params_file:=/path/to/params.yaml scan_topic:=front/scan pose_topic:=amcl_pose

Topic arguments are relative to the namespace. The params file's ``/**:`` key applies to
the node in any namespace; a params file that does not exist is an error (launch_ros would
only warn and start the node with its defaults). The pose topic's type is the params
file's ``pose_type``; with ``pose_source: tf`` the node reads ``tf`` and ``tf_static``
instead, remapped into the namespace as Nav2's launch files do.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

PACKAGE = "mrf_occupancy_ros"
TOPICS = {
    "scan": "sensor_msgs/LaserScan input",
    "pose": "Pose of the base in map_frame (type: pose_type)",
    "map": "Filtered OccupancyGrid output",
    "map_raw": "Raw OccupancyGrid output",
    "map_metadata": "MapMetaData output",
}


class MissingParamsFile(RuntimeError):
    """The params_file argument names no file."""


def mapper_node(context, *args, **kwargs):
    """The node, once params_file is known to exist."""
    params_file = LaunchConfiguration("params_file").perform(context)
    if not os.path.isfile(params_file):
        raise MissingParamsFile(f"params_file '{params_file}' does not exist")
    remappings = [(topic, LaunchConfiguration(f"{topic}_topic")) for topic in TOPICS]
    remappings += [("/tf", "tf"), ("/tf_static", "tf_static")]
    return [
        Node(
            package=PACKAGE,
            executable="mrf_mapper",
            name="mrf_mapper",
            namespace=LaunchConfiguration("namespace"),
            output="screen",
            parameters=[params_file, {"use_sim_time": LaunchConfiguration("use_sim_time")}],
            remappings=remappings,
        )
    ]


def generate_launch_description() -> LaunchDescription:
    default_params = os.path.join(get_package_share_directory(PACKAGE), "config", "mrf_mapper.yaml")
    arguments = [
        DeclareLaunchArgument("namespace", default_value="", description="Namespace of the node (a robot's)"),
        DeclareLaunchArgument(
            "params_file", default_value=default_params, description="ROS 2 params file of the mapper"
        ),
        DeclareLaunchArgument("use_sim_time", default_value="false", description="Use the /clock topic"),
        *(
            DeclareLaunchArgument(f"{topic}_topic", default_value=topic, description=description)
            for topic, description in TOPICS.items()
        ),
    ]
    return LaunchDescription([*arguments, OpaqueFunction(function=mapper_node)])
