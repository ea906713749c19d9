"""ROS 2 layer: thin nodes over the ROS-free core (the only package that imports rclpy)."""
