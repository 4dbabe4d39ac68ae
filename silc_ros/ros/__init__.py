"""The thin ROS 2 shell: topics, QoS and conversions, node parameters, the three nodes, bag reading.

The only subpackage (with :mod:`silc_ros.cli`) that imports rclpy or ROS message types.
"""
