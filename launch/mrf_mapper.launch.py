"""Start the mrf_mapper node with the installed params file.

    ros2 launch mrf_occupancy_ros mrf_mapper.launch.py
    ros2 launch mrf_occupancy_ros mrf_mapper.launch.py params_file:=/path/to/params.yaml \
        scan_topic:=/front/scan pose_topic:=/robot/pose map_topic:=/map map_raw_topic:=/map_raw

The pose topic's type is the params file's ``pose_type`` (PoseStamped by default; set it
to nav_msgs/msg/Odometry or geometry_msgs/msg/PoseWithCovarianceStamped there). Poses
must come at least as often as pose_tolerance allows around each scan's stamp.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

PACKAGE = "mrf_occupancy_ros"


def generate_launch_description() -> LaunchDescription:
    default_params = os.path.join(get_package_share_directory(PACKAGE), "config", "mrf_mapper.yaml")
    arguments = [
        DeclareLaunchArgument(
            "params_file", default_value=default_params, description="ROS 2 params file of the mapper"
        ),
        DeclareLaunchArgument("scan_topic", default_value="scan", description="sensor_msgs/LaserScan input"),
        DeclareLaunchArgument(
            "pose_topic", default_value="pose", description="Pose of the base in map_frame (type: pose_type)"
        ),
        DeclareLaunchArgument("map_topic", default_value="map", description="Filtered OccupancyGrid output"),
        DeclareLaunchArgument(
            "map_raw_topic", default_value="map_raw", description="Raw OccupancyGrid output"
        ),
        DeclareLaunchArgument("use_sim_time", default_value="false", description="Use the /clock topic"),
    ]
    mapper = Node(
        package=PACKAGE,
        executable="mrf_mapper",
        name="mrf_mapper",
        output="screen",
        parameters=[
            LaunchConfiguration("params_file"),
            {"use_sim_time": LaunchConfiguration("use_sim_time")},
        ],
        remappings=[
            ("scan", LaunchConfiguration("scan_topic")),
            ("pose", LaunchConfiguration("pose_topic")),
            ("map", LaunchConfiguration("map_topic")),
            ("map_raw", LaunchConfiguration("map_raw_topic")),
        ],
    )
    return LaunchDescription([*arguments, mapper])
