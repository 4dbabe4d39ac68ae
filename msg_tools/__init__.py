"""msg_tools: echo, record, play and inspect ROS 2 topics and rosbag2 MCAP bags without ros2cli."""
