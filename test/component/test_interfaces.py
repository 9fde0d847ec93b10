"""interfaces/tf2_msgs, as `make setup` builds it into the venv: it imports with no
sourcing, its TFMessage is the Jazzy robots' own type (same RIHS01 type hash), and it
crosses DDS between two processes.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from support.dds import dds_environment, next_domain_id

TF_MESSAGE_HASH = "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"

PUBLISHER = """
import rclpy
from geometry_msgs.msg import TransformStamped
from tf2_msgs.msg import TFMessage

rclpy.init()
node = rclpy.create_node("tf_probe_publisher")
publisher = node.create_publisher(TFMessage, "/tf_probe", 10)
transform = TransformStamped()
transform.header.frame_id = "odom"
transform.header.stamp.sec = 42
transform.child_frame_id = "base_link"
transform.transform.translation.x = 1.5
transform.transform.rotation.w = 1.0
while rclpy.ok():  # until the test stops it
    publisher.publish(TFMessage(transforms=[transform]))
    rclpy.spin_once(node, timeout_sec=0.1)
"""

SUBSCRIBER = """
import json, time
import rclpy
from tf2_msgs.msg import TFMessage

rclpy.init()
node = rclpy.create_node("tf_probe_subscriber")
received = []
node.create_subscription(TFMessage, "/tf_probe", received.append, 10)
deadline = time.monotonic() + 30.0
while not received and time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.1)
publishers = node.get_publishers_info_by_topic("/tf_probe")
print(json.dumps({
    "transforms": [
        [t.header.frame_id, t.child_frame_id, t.header.stamp.sec, t.transform.translation.x]
        for t in (received[0].transforms if received else [])
    ],
    "types": sorted({p.topic_type for p in publishers}),
    "hashes": sorted({str(p.topic_type_hash) for p in publishers}),
}))
"""


def test_the_venv_imports_tf2_msgs_with_the_jazzy_type_hash() -> None:
    from rosbags.typesys import Stores, get_typestore
    from tf2_msgs.msg import TFMessage

    assert Path(sys.modules[TFMessage.__module__].__file__).is_relative_to(sys.prefix)
    TFMessage.__class__.__import_type_support__()
    assert TFMessage.__class__._TYPE_SUPPORT is not None
    description = json.loads((Path(sys.prefix) / "share/tf2_msgs/msg/TFMessage.json").read_text())
    hashes = {entry["type_name"]: entry["hash_string"] for entry in description["type_hashes"]}
    assert hashes["tf2_msgs/msg/TFMessage"] == TF_MESSAGE_HASH
    assert get_typestore(Stores.ROS2_JAZZY).hash_rihs01("tf2_msgs/msg/TFMessage") == TF_MESSAGE_HASH


@pytest.mark.dds
def test_a_tf_message_crosses_dds_between_two_processes() -> None:
    """The subscriber also reads the type and hash the publisher announces in discovery."""
    env = dds_environment(next_domain_id())
    publisher = subprocess.Popen(
        [sys.executable, "-c", PUBLISHER], env=env, stderr=subprocess.PIPE, text=True
    )
    try:
        result = subprocess.run(
            [sys.executable, "-c", SUBSCRIBER], env=env, capture_output=True, text=True, timeout=60
        )
    finally:
        publisher.terminate()
        publisher_errors = publisher.communicate(timeout=20)[1]
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout) == {
        "transforms": [["odom", "base_link", 42, 1.5]],
        "types": ["tf2_msgs/msg/TFMessage"],
        "hashes": [TF_MESSAGE_HASH],
    }, publisher_errors
